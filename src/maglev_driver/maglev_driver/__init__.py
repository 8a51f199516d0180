"""UDP protocol codec and unit conversions of the control board, and the driver node."""
