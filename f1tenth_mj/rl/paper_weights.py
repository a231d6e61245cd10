"""Reads a plain state_dict file (such as the paper's published actors) into numpy arrays."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch


def load_state_arrays(path: Path) -> dict[str, np.ndarray]:
    """The tensors of a state_dict file (torch.load with weights_only=True) as float64 numpy arrays."""
    state = torch.load(Path(path), map_location="cpu", weights_only=True)
    if not isinstance(state, dict):
        raise ValueError(f"{path}: not a state_dict (got {type(state).__name__})")
    return {key: value.detach().cpu().numpy().astype(np.float64) for key, value in state.items()}
