"""LQR/LQG/LQI levitation control, mode machine, conveyance trajectory and 2-DOF servo, and the controller node."""
