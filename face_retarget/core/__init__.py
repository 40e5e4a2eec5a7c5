"""The ROS-free core: pure functions and small classes on numpy arrays and tensors."""
