"""f1tenth_mj: a MuJoCo racing testbed for F1TENTH cars and the reward signals that train them."""

__version__ = "0.1.0"
