"""
The topic contract: how frames travel as ROS messages, and what a bad message is.

One package holds everything a producer, a bag or a test must agree on with
the nodes: the PointCloud2 schema of skeletons and objects
(:mod:`~skobj_ros.messages.clouds`), the Image encodings of masks, score
images and debug pictures (:mod:`~skobj_ros.messages.images`), header stamps
(:mod:`~skobj_ros.messages.stamps`), the rejection errors both codecs raise
(:mod:`~skobj_ros.messages.errors`), topic names per camera
(:mod:`~skobj_ros.messages.topics`) and the QoS names
(:mod:`~skobj_ros.messages.qos`).  Decoding reads attributes only, so rclpy
messages and ``rosbags``-decoded ones both work and nothing ROS is imported
until a message is built; core, nodes, bags and tools import from here.
"""
