"""Pose regression heads: backbone output -> (position (B, 3), raw quaternion (B, 4)).

- ``AffineHead`` (PoseNet, Kendall et al. 2015): FC 2048 + ReLU + dropout, FC 3 / FC 4.
- ``LSTMHead`` (PoseLSTM, Walch et al. 2017; the seed paper's "with LSTM"): FC 2048 +
  ReLU, reshaped to a 32 x 64 grid; one bidirectional LSTM reads its 32 rows and one
  its 64 columns, i.e. four directional LSTMs from the four corners of that grid. The
  grid is a reshaped vector of the globally pooled feature, so no image layout is left
  in it. Their final hidden states are concatenated, then dropout, FC 3 / FC 4.
- ``CornerLSTMHead`` (the seed paper's text: "four LSTMs which parse the DCNN-output
  feature map in different directions starting at each of the four image corners"):
  four LSTMs over the backbone's final spatial map (C x h x w, before global pooling),
  each scanning its h * w cells in a snake from one image corner
  (``corner_scan_orders``), their final hidden states concatenated, then dropout,
  FC 3 / FC 4.

Initial LSTM states are zeros, so both LSTM heads are deterministic in eval mode. A
head whose ``spatial`` is true takes the feature map (B, C, h, w); the others take the
pooled feature (B, C).
- ``AuxRegressor``: PoseNet's auxiliary regressor on a GoogLeNet inception map.

Quaternions are returned raw; ``PoseRegressor`` unit-normalises them. Each head's
``embed`` is the vector (``embed_dim`` wide) that its FC 3 / FC 4 read; the optional
variance layer (``uwpose.models.uncertainty``) reads the same vector.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from uwpose.errors import ConfigError

HEADS = ("affine", "lstm", "lstm_corners")
# Where each of CornerLSTMHead's four scans starts, in the order of its LSTMs.
CORNERS = ("top_left", "top_right", "bottom_right", "bottom_left")


class _PoseOutput(nn.Module):
    def __init__(self, in_dim: int):
        super().__init__()
        self.position = nn.Linear(in_dim, 3)
        self.quaternion = nn.Linear(in_dim, 4)

    def forward(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.position(h), self.quaternion(h)


class AffineHead(nn.Module):
    spatial = False  # takes the pooled feature

    def __init__(self, in_dim: int, hidden: int = 2048, dropout: float = 0.5):
        super().__init__()
        self.fc = nn.Linear(in_dim, hidden)
        self.dropout = nn.Dropout(dropout)
        self.embed_dim = hidden
        self.out = _PoseOutput(hidden)

    def embed(self, feature: torch.Tensor) -> torch.Tensor:
        """The vector FC 3 / FC 4 read (B, hidden)."""
        return self.dropout(F.relu(self.fc(feature)))

    def forward(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.out(self.embed(feature))


class LSTMHead(nn.Module):
    spatial = False  # takes the pooled feature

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
        self.embed_dim = 4 * lstm_hidden
        self.out = _PoseOutput(self.embed_dim)

    def embed(self, feature: torch.Tensor) -> torch.Tensor:
        """The vector FC 3 / FC 4 read (B, 4 x lstm_hidden)."""
        grid = F.relu(self.fc(feature)).reshape(-1, *self.grid)
        # No initial state given: nn.LSTM starts from zeros (random states make
        # predictions non-deterministic, a defect of public PoseLSTM code). Under CPU
        # bf16 autocast the LSTMs run in oneDNN's bf16 kernels: fp32 LSTM training on
        # the CPU measured 20-50x slower here.
        _, (h_rows, _) = self.rows(grid)
        _, (h_cols, _) = self.cols(grid.transpose(1, 2))
        # h_* is (2 directions, B, hidden); keep the batch axis even for B = 1.
        h = torch.cat([h_rows[0], h_rows[1], h_cols[0], h_cols[1]], dim=1)
        return self.dropout(h)

    def forward(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.out(self.embed(feature))


@lru_cache(maxsize=64)
def corner_scan_orders(height: int, width: int) -> tuple[tuple[int, ...], ...]:
    """The order in which each of the four corner scans visits the cells of an
    ``height`` x ``width`` map, as flat row-major indices (``row * width + col``).

    Scan k is a snake (boustrophedon) over the map turned by k x 90 degrees
    counter-clockwise, i.e. over the map as seen from corner k, so the four scans are one
    scan rotated to each corner:

    0. top-left: along the top row to the right, the next row back to the left, ...
    1. top-right: down the right column, up the next column to its left, ...
    2. bottom-right: along the bottom row to the left, the row above to the right, ...
    3. bottom-left: up the left column, down the next column to its right, ...

    Why a snake: every step goes to a neighbouring cell, so the recurrent state never
    jumps from one edge of the map to the other as a row-major scan does at each row end
    (which also ends two of four row-major scans where others start: a reversed copy).
    """
    grid = np.arange(height * width).reshape(height, width)
    orders = []
    for k in range(len(CORNERS)):
        turned = np.rot90(grid, k).copy()
        turned[1::2] = turned[1::2, ::-1]  # every other row backwards: a snake
        orders.append(tuple(int(i) for i in turned.reshape(-1)))
    return tuple(orders)


class CornerLSTMHead(nn.Module):
    """Four LSTMs over the backbone's spatial map, one from each image corner.

    (B, C, h, w) -> optional 1x1 conv to ``channels`` + ReLU -> four sequences of the
    h * w cells, in the orders of ``corner_scan_orders`` (top-left, top-right,
    bottom-right, bottom-left) -> four LSTMs (``lstm_hidden`` units each, zero initial
    states) -> final hidden states concatenated (4 x lstm_hidden) -> dropout -> FC 3 /
    FC 4. The sequence length follows the map: any backbone and any crop, a 1 x 1 map
    included (then the four scans read the same single cell).

    The 1x1 conv (``channels``; None: none) shares one projection of the C backbone
    channels between the four LSTMs: without it each LSTM's input weights grow with C
    (4 x 256 x 2048 per LSTM for ResNet-50, 8.4 M for the four against 0.5 M for the
    shared conv to 256), and every backbone's head gets the same LSTM sizes.
    """

    spatial = True  # takes the feature map before global pooling

    def __init__(
        self,
        in_channels: int,
        channels: int | None = 256,
        lstm_hidden: int = 256,
        dropout: float = 0.5,
    ):
        super().__init__()
        if channels is not None and channels < 1:
            raise ConfigError(f"model.corner_channels: expected null or >= 1, got {channels}")
        self.reduce = None if channels is None else nn.Conv2d(in_channels, channels, 1)
        width = in_channels if channels is None else channels
        self.scans = nn.ModuleList(nn.LSTM(width, lstm_hidden, batch_first=True) for _ in CORNERS)
        self.dropout = nn.Dropout(dropout)
        self.embed_dim = len(CORNERS) * lstm_hidden
        self.out = _PoseOutput(self.embed_dim)

    def sequences(self, feature_map: torch.Tensor) -> list[torch.Tensor]:
        """(B, C, h, w) -> the four scans' input sequences, each (B, h * w, C')."""
        x = feature_map if self.reduce is None else F.relu(self.reduce(feature_map))
        height, width = int(x.shape[2]), int(x.shape[3])
        # (B, h * w, C'): one row per cell, in row-major order; the scans gather from it.
        cells = x.flatten(2).transpose(1, 2)
        orders = corner_scan_orders(height, width)
        return [cells[:, torch.tensor(order, device=x.device)] for order in orders]

    def embed(self, feature_map: torch.Tensor) -> torch.Tensor:
        """The vector FC 3 / FC 4 read (B, 4 x lstm_hidden)."""
        # No initial state given: nn.LSTM starts from zeros (deterministic predictions).
        finals = [
            lstm(seq)[1][0][0]
            for lstm, seq in zip(self.scans, self.sequences(feature_map), strict=True)
        ]
        return self.dropout(torch.cat(finals, dim=1))

    def forward(self, feature_map: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.out(self.embed(feature_map))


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
    corner_channels: int | None = 256,
) -> nn.Module:
    """A head over ``in_dim`` backbone channels (the pooled feature's size)."""
    if name == "affine":
        return AffineHead(in_dim, hidden=hidden, dropout=dropout)
    if name == "lstm":
        return LSTMHead(in_dim, grid=lstm_grid, lstm_hidden=lstm_hidden, dropout=dropout)
    if name == "lstm_corners":
        return CornerLSTMHead(
            in_dim, channels=corner_channels, lstm_hidden=lstm_hidden, dropout=dropout
        )
    raise ConfigError(f"model.head: unknown head {name!r}; known heads: {', '.join(HEADS)}")
