"""Thin rclpy nodes: each adapts ROS messages to one piece of the core."""
