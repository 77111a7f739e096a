"""The ROS-free online path: frames, synchronization, the window, the recognizer, its health."""
