"""Trim, linearization, LQR and time-varying LQR for the TJ-FlyingFish (issue 4)."""
