"""Thin rclpy nodes: each adapts ROS messages and parameters to one piece of the live path
(`face_retarget.live`) or the method; `common` holds what they share (QoS, message conversion,
parameters that are read-only or honoured when set, and the one `main()`, `run_node`).
The `ros` face backend (`ros_face`) and the bag nodes (`bags`) are the ROS side too."""

__all__ = ['bags', 'common', 'ros_face']
