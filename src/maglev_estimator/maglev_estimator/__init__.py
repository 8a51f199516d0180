"""Kalman filter core, augmented drift observer, estimate health (NIS) and the estimator node."""
