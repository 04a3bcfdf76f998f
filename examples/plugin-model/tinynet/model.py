"""TinyNet: the smallest useful dogma-bench plugin model (docs/models.md, "The plugin contract").

Two 3 x 3 convolutions per frame, a running average of their features over the frames (the
recurrent state), and the five 1 x 1 heads. Fully convolutional, so it trains on crops and
predicts on the whole grid.
"""

import torch
from torch import nn

from dogma_bench.models import HEADS, GridModel, ModelOutput


class TinyNet(GridModel):
    """Two convolutions and a running average of their features over the frames: a plugin example."""

    # rule "constructor": train passes preset, in_channels and dropout; every other argument has a default
    def __init__(self, preset="small", in_channels=7, dropout=0.1, width=16, memory=0.5):
        # rule "config": every argument that shapes the model goes to GridModel.__init__, so that
        # config() holds it and a checkpoint rebuilds the same model
        super().__init__(preset=preset, in_channels=in_channels, dropout=dropout, width=width, memory=memory)
        self.memory = memory
        self.features = nn.Sequential(
            nn.Conv2d(in_channels, width, 3, padding=1), nn.ReLU(),
            nn.Conv2d(width, width, 3, padding=1), nn.ReLU(), nn.Dropout2d(dropout),
        )
        self.heads = nn.ModuleDict({name: nn.Conv2d(width, k, 1) for name, k in HEADS.items()})

    def forward(self, x, state=None):
        # x: [B, T, C, rows, cols] float32, channels in the store's order
        B, T, C, rows, cols = x.shape
        # the raw velocities and variances span orders of magnitude: squash them to a few units
        x = torch.sign(x) * torch.log1p(x.abs())
        f = self.features(x.reshape(B * T, C, rows, cols)).reshape(B, T, -1, rows, cols)
        # rule "state": a tensor [B, width, rows, cols] (or None at the start), given back next call
        steps = []
        for t in range(T):
            state = f[:, t] if state is None else self.memory * state + (1 - self.memory) * f[:, t]
            steps.append(state)
        h = torch.stack(steps, dim=1).reshape(B * T, -1, rows, cols)
        out = {name: head(h).reshape(B, T, -1, rows, cols) for name, head in self.heads.items()}
        # rule "heads": [B, T, K, rows, cols] each; static and iou are probabilities in [0, 1]
        out["static"], out["iou"] = torch.sigmoid(out["static"]), torch.sigmoid(out["iou"])
        return ModelOutput(**out), state
