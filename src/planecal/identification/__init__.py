"""Identification and statistics: NLS and ILM on plane touches and 3-D points, observability
and identifiability, outliers, cross-validation, the calibration pipeline."""
