# Rotation vector (axis-angle) through the exponential map.
name: rotvec
