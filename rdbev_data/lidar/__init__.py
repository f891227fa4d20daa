"""rdbev_data.lidar"""
