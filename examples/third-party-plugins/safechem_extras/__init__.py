"""safechem-extras: a split-conformal quantile calibrator and a hysteresis switcher."""
