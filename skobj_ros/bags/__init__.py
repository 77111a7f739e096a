"""Recorded bags: rosbag2 / MCAP reading and writing, and offline inference on a bag."""
