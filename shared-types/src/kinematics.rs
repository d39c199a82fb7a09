//! Robot kinematics.
