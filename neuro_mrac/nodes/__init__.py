"""Thin rclpy adapters, one node per block of the control loop."""
