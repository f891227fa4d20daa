"""rdbev_data.sim"""
