"""rdbev_data.sources"""
