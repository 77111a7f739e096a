"""skobj_ros: skeleton + object action recognition (PoseConv3D) for ROS 2."""

__version__ = '0.1.0'
