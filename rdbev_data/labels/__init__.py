"""rdbev_data.labels"""
