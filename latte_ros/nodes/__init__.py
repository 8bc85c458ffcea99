"""Thin rclpy nodes: parameters in, messages converted by msgs_util, one core call, messages out."""
