"""rdbev_data.store"""
