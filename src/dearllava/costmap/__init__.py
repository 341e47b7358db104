"""costmap"""
