"""rdbev_data.eval"""
