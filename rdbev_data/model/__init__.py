"""rdbev_data.model"""
