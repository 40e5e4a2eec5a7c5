"""rosbag2 recording and replay nodes (`bag_record`, `bag_replay`): there is no `ros2 bag` on a
PyPI install, and CI replays committed bags through the graph with these."""

__all__ = ['record', 'replay']
