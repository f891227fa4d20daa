"""rdbev_data.radar"""
