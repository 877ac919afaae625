"""From recorder dataset items to LiMA training batches (tensors, normalized)."""

from __future__ import annotations

import numpy as np
import torch

from recorder.dataset import EpisodeDataset


def collate(items: list[dict], dataset: EpisodeDataset) -> dict:
    """Stack dataset items: images in [0, 1] as (B, 3, H, W) per camera; state and action normalized."""
    st, ac = dataset.state_stats, dataset.action_stats

    def imgs(key: str, future: bool) -> dict[str, torch.Tensor]:
        out = {}
        for cam in dataset.cameras:
            arr = np.stack([it[key][cam][0] if future else it[key][cam] for it in items])  # (B, H, W, 3)
            out[cam] = torch.from_numpy(arr).permute(0, 3, 1, 2).float() / 255.0
        return out

    return {
        "images": imgs("images", False),
        "future_images": imgs("future_images", True),
        "state": torch.from_numpy(np.stack([st.normalize(it["state"]) for it in items])).float(),
        "action": torch.from_numpy(np.stack([ac.normalize(it["action"]) for it in items])).float(),
        "action_is_pad": torch.from_numpy(np.stack([it["action_is_pad"] for it in items])),
        "instruction": [it["instruction"] for it in items],
    }
