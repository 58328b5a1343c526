"""The DoP/intensity fusion network of the seed paper's Fig. 2 (eq. 2).

Each plane is convolved on its own (grouped convolutions), the two feature
sets are concatenated, and an MLP outputs the two weights (DoP_weight,
I_weight); the detector input is I_final = DoP_weight·P + I_weight·I, clamped
to [0, 1] (src/detect/fusion.rs). The network sees a 64×64 thumbnail of the
normalised planes and gives one weight pair per frame.
"""
import torch
from torch import nn

THUMB = 64  # thumbnail side; must equal stairsense::detect::fusion::THUMB_PX


class FusionNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(2, 8, 3, stride=2, padding=1, groups=2), nn.ReLU(),
            nn.Conv2d(8, 16, 3, stride=2, padding=1, groups=2), nn.ReLU(),
            nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.mlp = nn.Sequential(nn.Linear(16, 16), nn.ReLU(), nn.Linear(16, 2))

    def forward(self, planes):
        """planes [B, 2, 64, 64] (dop_n, intensity_n) → weights [B, 2] (DoP_weight, I_weight) in (0, 2)."""
        return 2.0 * torch.sigmoid(self.mlp(self.features(planes)))


def fuse(weights, dop_n, intensity_n):
    """Eq. 2, clamped: weights [B, 2], planes [B, H, W] → [B, H, W]."""
    wd = weights[:, 0].view(-1, 1, 1)
    wi = weights[:, 1].view(-1, 1, 1)
    return torch.clamp(wd * dop_n + wi * intensity_n, 0.0, 1.0)
