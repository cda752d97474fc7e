"""Networks: the GR00T N1.5 backbone and shared encoders."""
