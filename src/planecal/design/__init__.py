"""Pose design: the noise amplification index study and pose selection."""
