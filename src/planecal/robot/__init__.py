"""Robot descriptions (standard/modified DH, URDF, built-ins) and their conversion to and from
the identification model (the paper's frame definitions). Builds on ``planecal.core``."""
