"""Bag recording, reading, recovery, replay and reports (rosbag2 layout, MCAP storage)."""
