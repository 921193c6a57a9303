"""Thin rclpy nodes: each converts messages, holds state and calls the ROS-free core."""
