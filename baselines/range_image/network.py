"""A small SalsaNext-style encoder-decoder over range images (the LMNet backbone).

The blocks follow SalsaNext (Cortinhal et al. 2020): a residual context module of 1x1 and
dilated 3x3 convolutions, residual encoder blocks that concatenate 3x3, dilated 3x3 and
dilated 2x2 branches before average pooling, and decoder blocks that upsample with pixel
shuffle and fuse the encoder's skip features. SalsaNext uses widths 32-256 (6.7 M
parameters); the default here is narrower, so that it trains on a CPU in minutes.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

SALSANEXT_PARAMETERS = 6.7e6


def conv(cin: int, cout: int, k: int = 3, dilation: int = 1) -> nn.Conv2d:
    # "same" padding for odd kernels; the 2x2 dilated branch pads 1 and stays same-size.
    pad = dilation * (k - 1) // 2 if k % 2 else 1
    return nn.Conv2d(cin, cout, k, padding=pad, dilation=dilation)


class ContextBlock(nn.Module):
    """1x1 projection, then a 3x3 and a dilated 3x3 convolution on a residual path."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.proj = conv(cin, cout, 1)
        self.conv1, self.bn1 = conv(cout, cout, 3), nn.BatchNorm2d(cout)
        self.conv2, self.bn2 = conv(cout, cout, 3, dilation=2), nn.BatchNorm2d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        short = F.leaky_relu(self.proj(x))
        y = self.bn1(F.leaky_relu(self.conv1(short)))
        y = self.bn2(F.leaky_relu(self.conv2(y)))
        return short + y


class MultiBranch(nn.Module):
    """3x3, dilated 3x3 and dilated 2x2 branches in sequence, concatenated and fused by 1x1."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.c1, self.b1 = conv(cin, cout, 3), nn.BatchNorm2d(cout)
        self.c2, self.b2 = conv(cout, cout, 3, dilation=2), nn.BatchNorm2d(cout)
        self.c3, self.b3 = conv(cout, cout, 2, dilation=2), nn.BatchNorm2d(cout)
        self.fuse, self.bf = conv(3 * cout, cout, 1), nn.BatchNorm2d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a = self.b1(F.leaky_relu(self.c1(x)))
        b = self.b2(F.leaky_relu(self.c2(a)))
        c = self.b3(F.leaky_relu(self.c3(b)))
        return self.bf(F.leaky_relu(self.fuse(torch.cat([a, b, c], dim=1))))


class EncoderBlock(nn.Module):
    """Residual multi-branch block; returns (pooled output, pre-pool skip features)."""

    def __init__(self, cin: int, cout: int, dropout: float, pool: bool = True) -> None:
        super().__init__()
        self.short = conv(cin, cout, 1)
        self.body = MultiBranch(cin, cout)
        self.drop = nn.Dropout2d(dropout)
        self.pool = nn.AvgPool2d(3, stride=2, padding=1) if pool else nn.Identity()

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        skip = self.drop(F.leaky_relu(self.short(x)) + self.body(x))
        return self.pool(skip), skip


class DecoderBlock(nn.Module):
    """Pixel-shuffle upsampling (channels / 4), concatenation with the skip, multi-branch fusion."""

    def __init__(self, cin: int, cskip: int, cout: int, dropout: float) -> None:
        super().__init__()
        self.drop = nn.Dropout2d(dropout)
        self.body = MultiBranch(cin // 4 + cskip, cout)

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        up = F.pixel_shuffle(x, 2)
        return self.drop(self.body(torch.cat([self.drop(up), skip], dim=1)))


class RangeNet(nn.Module):
    """Encoder-decoder producing one moving logit per pixel.

    Args:
        in_channels: 5 base channels plus the residual channels.
        widths: context width, then the width of each encoder level; each level halves H and W.
        dropout: SalsaNext's spatial dropout (0.2 there).

    Example:
        >>> net = RangeNet(in_channels=6, widths=(8, 16, 16))
        >>> net(torch.zeros(1, 6, 16, 64)).shape
        torch.Size([1, 1, 16, 64])
    """

    def __init__(self, in_channels: int, widths: tuple[int, ...] = (16, 32, 64, 64, 64), dropout: float = 0.1) -> None:
        super().__init__()
        widths = tuple(int(w) for w in widths)
        if any(w % 4 for w in widths[1:]):
            raise ValueError(f"encoder widths must be multiples of 4 for pixel shuffle, got {widths}")
        self.levels = len(widths) - 1
        self.context = nn.Sequential(ContextBlock(in_channels, widths[0]), ContextBlock(widths[0], widths[0]))
        self.down = nn.ModuleList(EncoderBlock(a, b, dropout) for a, b in zip(widths[:-1], widths[1:]))
        self.bottleneck = EncoderBlock(widths[-1], widths[-1], dropout, pool=False)
        # Decoder level i upsamples to encoder level i's resolution and fuses its skip.
        ups, cin = [], widths[-1]
        for skip_width in reversed(widths[1:]):
            cout = max(4, skip_width // 2 // 4 * 4)
            ups.append(DecoderBlock(cin, skip_width, cout, dropout))
            cin = cout
        self.up = nn.ModuleList(ups)
        self.head = nn.Conv2d(cin, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        m = 1 << self.levels
        # Pad to a multiple of 2^levels so that pooling and pixel shuffle line up; crop back after.
        ph, pw = (-h) % m, (-w) % m
        if ph or pw:
            x = F.pad(x, (0, pw, 0, ph))
        y = self.context(x)
        skips = []
        for block in self.down:
            y, skip = block(y)
            skips.append(skip)
        y, _ = self.bottleneck(y)
        for block, skip in zip(self.up, reversed(skips)):
            y = block(y, skip)
        return self.head(y)[..., :h, :w]


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
