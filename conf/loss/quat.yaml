# Squared quaternion distance min(|q - q_gt|, |q + q_gt|)^2.
name: quat
