"""Pose regression heads: pooled feature -> (position (B, 3), raw quaternion (B, 4)).

- ``AffineHead`` (PoseNet, Kendall et al. 2015): FC 2048 + ReLU + dropout, FC 3 / FC 4.
- ``LSTMHead`` (PoseLSTM, Walch et al. 2017; the seed paper's "with LSTM"): FC 2048 +
  ReLU, reshaped to a 32 x 64 grid; one bidirectional LSTM reads its 32 rows and one
  its 64 columns, i.e. four directional LSTMs from the four corners. Their final
  hidden states are concatenated, then dropout, FC 3 / FC 4. Initial states are
  zeros, so the head is deterministic in eval mode.
- ``AuxRegressor``: PoseNet's auxiliary regressor on a GoogLeNet inception map.

Quaternions are returned raw; ``PoseRegressor`` unit-normalises them.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from uwpose.errors import ConfigError

HEADS = ("affine", "lstm")


class _PoseOutput(nn.Module):
    def __init__(self, in_dim: int):
        super().__init__()
        self.position = nn.Linear(in_dim, 3)
        self.quaternion = nn.Linear(in_dim, 4)

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.position(h), self.quaternion(h)


class AffineHead(nn.Module):
    def __init__(self, in_dim: int, hidden: int = 2048, dropout: float = 0.5):
        super().__init__()
        self.fc = nn.Linear(in_dim, hidden)
        self.dropout = nn.Dropout(dropout)
        self.out = _PoseOutput(hidden)

    def forward(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.out(self.dropout(F.relu(self.fc(feature))))


class LSTMHead(nn.Module):
    def __init__(
        self,
        in_dim: int,
        grid: tuple[int, int] = (32, 64),
        lstm_hidden: int = 256,
        dropout: float = 0.5,
    ):
        super().__init__()
        self.grid = (int(grid[0]), int(grid[1]))
        rows, cols = self.grid
        self.fc = nn.Linear(in_dim, rows * cols)
        self.rows = nn.LSTM(cols, lstm_hidden, batch_first=True, bidirectional=True)
        self.cols = nn.LSTM(rows, lstm_hidden, batch_first=True, bidirectional=True)
        self.dropout = nn.Dropout(dropout)
        self.out = _PoseOutput(4 * lstm_hidden)

    def forward(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        grid = F.relu(self.fc(feature)).reshape(-1, *self.grid)
        # No initial state given: nn.LSTM starts from zeros (random states make
        # predictions non-deterministic, a defect of public PoseLSTM code). Under CPU
        # bf16 autocast the LSTMs run in oneDNN's bf16 kernels: fp32 LSTM training on
        # the CPU measured 20-50x slower here.
        _, (h_rows, _) = self.rows(grid)
        _, (h_cols, _) = self.cols(grid.transpose(1, 2))
        # h_* is (2 directions, B, hidden); keep the batch axis even for B = 1.
        h = torch.cat([h_rows[0], h_rows[1], h_cols[0], h_cols[1]], dim=1)
        return self.out(self.dropout(h))


class AuxRegressor(nn.Module):
    """avgpool to 4 x 4, 1x1 conv 128 + ReLU, FC 1024 + ReLU, dropout 0.7, FC 3 / FC 4.

    The adaptive pool equals PoseNet's 5x5/3 average pool on the 14 x 14 map of a
    224 px input and keeps the head valid at smaller inputs.
    """

    def __init__(self, in_channels: int, dropout: float = 0.7):
        super().__init__()
        self.pool = nn.AdaptiveAvgPool2d(4)
        self.conv = nn.Conv2d(in_channels, 128, kernel_size=1)
        self.fc = nn.Linear(128 * 16, 1024)
        self.dropout = nn.Dropout(dropout)
        self.out = _PoseOutput(1024)

    def forward(self, feature_map: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = F.relu(self.conv(self.pool(feature_map)))
        return self.out(self.dropout(F.relu(self.fc(torch.flatten(x, 1)))))


def build_head(
    name: str,
    in_dim: int,
    hidden: int = 2048,
    dropout: float = 0.5,
    lstm_hidden: int = 256,
    lstm_grid: tuple[int, int] = (32, 64),
) -> nn.Module:
    if name == "affine":
        return AffineHead(in_dim, hidden=hidden, dropout=dropout)
    if name == "lstm":
        return LSTMHead(in_dim, grid=lstm_grid, lstm_hidden=lstm_hidden, dropout=dropout)
    raise ConfigError(f"model.head: unknown head {name!r}; known heads: {', '.join(HEADS)}")
