"""Kalman filter core, augmented drift observer, estimate health (NIS) and the estimator node.

Pure modules (no rclpy): ``observer`` (the filter), ``design`` (Table 4.1
weights, discrete design conventions), ``health`` (NIS, raw-sensor faults),
``calibration`` (steady Hall voltages, plant-file update), ``ltr`` (LQG/LTR
study), ``metrics`` (estimation error against ground truth). ROS:
``estimator_node`` (``node_config`` holds its parameters). See docs/estimator.md.
"""
