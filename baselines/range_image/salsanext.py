"""SalsaNext (Cortinhal et al. 2020) as the LiDAR-MOS release trains it for LMNet.

Module names and shapes follow the release's ``SalsaNext`` class, so its ``SalsaNext_valid_best``
state dicts load unchanged (without the ``module.`` prefix ``nn.DataParallel`` adds):
``downCntx.conv1.weight``, ``resBlock1.bn4.running_var``, ``upBlock4.conv4.bias``,
``logits.weight``, ... 312 tensors, 6,711,267 parameters for the MOS release (``in_channels``
5 + 8 residual images, 3 classes: unlabeled, static, moving).

Both the input depth and the classes are parameters: ``SalsaNext(nclasses=20, in_channels=5)``
is the semantic SalsaNext / RangeNet++ release network (range, x, y, z, remission; the
SemanticKITTI classes). Like the release, :meth:`SalsaNext.forward` ends with a softmax over
the classes.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

MOS_PARAMETERS = 6_711_267  # in_channels 13, nclasses 3


def _conv_bn_act(conv: nn.Conv2d, bn: nn.BatchNorm2d, x: torch.Tensor) -> torch.Tensor:
    # SalsaNext normalises after the activation: conv -> LeakyReLU -> BN.
    return bn(F.leaky_relu(conv(x)))


class ResContextBlock(nn.Module):
    """1x1 projection (the shortcut), then a 3x3 and a dilated 3x3 convolution added to it."""

    def __init__(self, in_filters: int, out_filters: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_filters, out_filters, 1)
        self.conv2 = nn.Conv2d(out_filters, out_filters, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(out_filters)
        self.conv3 = nn.Conv2d(out_filters, out_filters, 3, dilation=2, padding=2)
        self.bn2 = nn.BatchNorm2d(out_filters)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shortcut = F.leaky_relu(self.conv1(x))
        return shortcut + _conv_bn_act(self.conv3, self.bn2, _conv_bn_act(self.conv2, self.bn1, shortcut))


class ResBlock(nn.Module):
    """Encoder block: 3x3, dilated 3x3 and dilated 2x2 branches in sequence, concatenated,
    fused by 1x1 and added to a 1x1 shortcut; then dropout and 3x3 average pooling (stride 2).

    With ``pooling`` it returns (pooled, pre-pool features for the skip connection).
    """

    def __init__(self, in_filters: int, out_filters: int, dropout_rate: float, pooling: bool = True,
                 drop_out: bool = True) -> None:
        super().__init__()
        self.pooling, self.drop_out = pooling, drop_out
        self.conv1 = nn.Conv2d(in_filters, out_filters, 1)
        self.conv2 = nn.Conv2d(in_filters, out_filters, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(out_filters)
        self.conv3 = nn.Conv2d(out_filters, out_filters, 3, dilation=2, padding=2)
        self.bn2 = nn.BatchNorm2d(out_filters)
        self.conv4 = nn.Conv2d(out_filters, out_filters, 2, dilation=2, padding=1)
        self.bn3 = nn.BatchNorm2d(out_filters)
        self.conv5 = nn.Conv2d(3 * out_filters, out_filters, 1)
        self.bn4 = nn.BatchNorm2d(out_filters)
        self.dropout = nn.Dropout2d(p=dropout_rate)
        if pooling:
            self.pool = nn.AvgPool2d(kernel_size=3, stride=2, padding=1)

    def forward(self, x: torch.Tensor):
        shortcut = F.leaky_relu(self.conv1(x))
        a = _conv_bn_act(self.conv2, self.bn1, x)
        b = _conv_bn_act(self.conv3, self.bn2, a)
        c = _conv_bn_act(self.conv4, self.bn3, b)
        features = shortcut + _conv_bn_act(self.conv5, self.bn4, torch.cat((a, b, c), dim=1))
        out = self.dropout(features) if self.drop_out else features
        if self.pooling:
            return self.pool(out), features
        return out


class UpBlock(nn.Module):
    """Decoder block: pixel shuffle (channels / 4, twice the resolution), concatenation with the
    skip features, then the three-branch convolution and its 1x1 fusion."""

    def __init__(self, in_filters: int, out_filters: int, dropout_rate: float, drop_out: bool = True) -> None:
        super().__init__()
        self.drop_out = drop_out
        self.dropout1 = nn.Dropout2d(p=dropout_rate)
        self.dropout2 = nn.Dropout2d(p=dropout_rate)
        self.conv1 = nn.Conv2d(in_filters // 4 + 2 * out_filters, out_filters, 3, padding=1)
        self.bn1 = nn.BatchNorm2d(out_filters)
        self.conv2 = nn.Conv2d(out_filters, out_filters, 3, dilation=2, padding=2)
        self.bn2 = nn.BatchNorm2d(out_filters)
        self.conv3 = nn.Conv2d(out_filters, out_filters, 2, dilation=2, padding=1)
        self.bn3 = nn.BatchNorm2d(out_filters)
        self.conv4 = nn.Conv2d(3 * out_filters, out_filters, 1)
        self.bn4 = nn.BatchNorm2d(out_filters)
        self.dropout3 = nn.Dropout2d(p=dropout_rate)

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        up = F.pixel_shuffle(x, 2)
        if self.drop_out:
            up = self.dropout1(up)
        merged = torch.cat((up, skip), dim=1)
        if self.drop_out:
            merged = self.dropout2(merged)
        a = _conv_bn_act(self.conv1, self.bn1, merged)
        b = _conv_bn_act(self.conv2, self.bn2, a)
        c = _conv_bn_act(self.conv3, self.bn3, b)
        out = _conv_bn_act(self.conv4, self.bn4, torch.cat((a, b, c), dim=1))
        return self.dropout3(out) if self.drop_out else out


class SalsaNext(nn.Module):
    """SalsaNext: three context blocks at width 32, five encoder blocks (64, 128, 256, 256, 256;
    four of them halve H and W), four decoder blocks back to width 32, a 1x1 classifier and a softmax.

    Args:
        nclasses: output classes (MOS release: 3; semantic release: 20).
        in_channels: input depth (MOS release: 5 + N residual images; semantic release: 5).
        dropout: spatial dropout of the encoder and decoder blocks (0.2 in the release).

    H and W must be multiples of 16 (the release's are 64 x 2048).

    Example:
        >>> net = SalsaNext(nclasses=3, in_channels=13).eval()
        >>> sum(p.numel() for p in net.parameters())
        6711267
        >>> net(torch.zeros(1, 13, 16, 32)).sum(dim=1).allclose(torch.ones(1, 16, 32))
        True
    """

    def __init__(self, nclasses: int = 3, in_channels: int = 13, dropout: float = 0.2) -> None:
        super().__init__()
        self.nclasses, self.in_channels = int(nclasses), int(in_channels)
        self.downCntx = ResContextBlock(self.in_channels, 32)
        self.downCntx2 = ResContextBlock(32, 32)
        self.downCntx3 = ResContextBlock(32, 32)
        self.resBlock1 = ResBlock(32, 64, dropout, pooling=True, drop_out=False)
        self.resBlock2 = ResBlock(64, 128, dropout, pooling=True)
        self.resBlock3 = ResBlock(128, 256, dropout, pooling=True)
        self.resBlock4 = ResBlock(256, 256, dropout, pooling=True)
        self.resBlock5 = ResBlock(256, 256, dropout, pooling=False)
        self.upBlock1 = UpBlock(256, 128, dropout)
        self.upBlock2 = UpBlock(128, 128, dropout)
        self.upBlock3 = UpBlock(128, 64, dropout)
        self.upBlock4 = UpBlock(64, 32, dropout, drop_out=False)
        self.logits = nn.Conv2d(32, self.nclasses, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, in_channels, H, W) -> (B, nclasses, H, W) class probabilities."""
        context = self.downCntx3(self.downCntx2(self.downCntx(x)))
        down0, skip0 = self.resBlock1(context)
        down1, skip1 = self.resBlock2(down0)
        down2, skip2 = self.resBlock3(down1)
        down3, skip3 = self.resBlock4(down2)
        bottom = self.resBlock5(down3)
        up = self.upBlock1(bottom, skip3)
        up = self.upBlock2(up, skip2)
        up = self.upBlock3(up, skip1)
        up = self.upBlock4(up, skip0)
        return F.softmax(self.logits(up), dim=1)


def strip_data_parallel(state_dict: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Drop the ``module.`` prefix ``nn.DataParallel`` puts before every key."""
    return {k[len("module."):] if k.startswith("module.") else k: v for k, v in state_dict.items()}
