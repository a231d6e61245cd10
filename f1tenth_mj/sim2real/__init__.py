"""The sim-to-real gap: the kinematic model against the MuJoCo car, open loop, closed loop and in transfer."""
