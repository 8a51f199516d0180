"""Thin rclpy helpers shared by the maglev nodes (parameters, QoS, shutdown)."""
