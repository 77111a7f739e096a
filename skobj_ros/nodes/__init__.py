"""rclpy nodes: thin wiring of topics and parameters onto the core modules."""
