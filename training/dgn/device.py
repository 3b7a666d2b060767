"""Where the trainers' tensors live: the device chosen once per run (``--device``) and the
conversion of numpy batches and observations to tensors on it.

Used by the trainers, the export (golden vectors) and the tools; imports nothing of the
package.
"""

from __future__ import annotations

import numpy as np
import torch

_DEVICE = torch.device("cpu")


def device() -> torch.device:
    """Where the trainers keep their networks and batches (``--device``; CPU by default)."""
    return _DEVICE


def use_device(name: str) -> torch.device:
    """``auto``: the first CUDA device when torch sees one, else the CPU; or a torch device
    name (``cpu``, ``cuda``, ``cuda:1``). Refuses a CUDA device torch cannot use."""
    global _DEVICE
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    dev = torch.device(name)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"--device {name}: this torch ({torch.__version__}) sees no CUDA device; use --device cpu or auto")
    _DEVICE = dev
    return dev


def tensor(a: np.ndarray) -> torch.Tensor:
    """A numpy batch as a tensor on the trainers' device."""
    return torch.from_numpy(a).to(_DEVICE)


def to_t(obs_feats, obs_nb, obs_mask):
    return tensor(np.array(obs_feats)), tensor(obs_nb.astype(np.int64)), tensor(obs_mask.astype(np.float32))
