"""Classic planners, plain callables of the simulator state that return (speed_ref, steering_ref)."""
