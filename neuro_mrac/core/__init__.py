"""The paper's mathematics in plain numpy; nothing here imports ROS."""
