"""The compact LSeg-style image encoder: RGB in, per-pixel embeddings in the text encoder's
space out, at stride 2 (the LSeg export contract).

A small encoder-decoder of depthwise-separable blocks (MobileNet-style) down to stride 16, with
dilated blocks and a global-pool branch for room-scale context (a floor and a wall differ
mostly by where they are), and skip connections back up to stride 2. The last layer is a
1x1 convolution without bias from 32 channels to the embedding width: the embeddings live in
a 32-dimensional subspace of the text space, which is all a handful of classes need, and it
lets training score them against the labels without building the full-width tensor
(`LsegNet.scores`).
"""

import torch
from torch import nn
from torch.nn import functional as F


def conv_bn(cin, cout, stride=1, groups=1, dilation=1, kernel=3):
    pad = dilation * (kernel // 2)
    return nn.Sequential(
        nn.Conv2d(cin, cout, kernel, stride, pad, dilation=dilation, groups=groups, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class Separable(nn.Module):
    """Depthwise 3x3 then pointwise 1x1, with a residual when the shapes allow."""

    def __init__(self, cin, cout, stride=1, dilation=1):
        super().__init__()
        self.dw = conv_bn(cin, cin, stride, groups=cin, dilation=dilation)
        self.pw = conv_bn(cin, cout, kernel=1)
        self.residual = stride == 1 and cin == cout

    def forward(self, x):
        y = self.pw(self.dw(x))
        return x + y if self.residual else y


class LsegNet(nn.Module):
    def __init__(self, embedding_dim=384, width=(24, 48, 96, 160), head=32):
        super().__init__()
        c1, c2, c3, c4 = width
        self.stem = nn.Sequential(conv_bn(3, c1, stride=2), Separable(c1, c1))  # 1/2
        self.enc2 = nn.Sequential(Separable(c1, c2, stride=2), Separable(c2, c2))  # 1/4
        self.enc3 = nn.Sequential(Separable(c2, c3, stride=2), Separable(c3, c3), Separable(c3, c3))  # 1/8
        self.enc4 = nn.Sequential(
            Separable(c3, c4, stride=2), Separable(c4, c4, dilation=2), Separable(c4, c4, dilation=4), Separable(c4, c4)
        )  # 1/16
        self.context = conv_bn(c4, c4, kernel=1)
        self.up3 = nn.Sequential(conv_bn(c4 * 2 + c3, c3, kernel=1), Separable(c3, c3))
        self.up2 = nn.Sequential(conv_bn(c3 + c2, c2, kernel=1), Separable(c2, c2))
        self.up1 = nn.Sequential(conv_bn(c2 + c1, head, kernel=1), Separable(head, head))
        self.head = nn.Conv2d(head, embedding_dim, 1, bias=False)

    def trunk(self, image):
        """The 32-channel stride-2 map the head projects into the embedding space."""
        x1 = self.stem(image)
        x2 = self.enc2(x1)
        x3 = self.enc3(x2)
        x4 = self.enc4(x3)
        g = self.context(x4.mean(dim=(2, 3), keepdim=True)).expand_as(x4)
        up = lambda x, ref: F.interpolate(x, size=ref.shape[2:], mode="bilinear", align_corners=False)
        y = self.up3(torch.cat([up(torch.cat([x4, g], 1), x3), x3], 1))
        y = self.up2(torch.cat([up(y, x2), x2], 1))
        return self.up1(torch.cat([up(y, x1), x1], 1))

    def forward(self, image):
        """The exported graph: [N, 3, H, W] normalised RGB -> [N, D, H/2, W/2] embeddings."""
        return self.head(self.trunk(image))

    def scores(self, image, labels, temperature=0.07):
        """Cosine logits (1/temperature) · cos(f, e) at stride 2 against unit label embeddings
        `labels` [K, D], without the D-wide tensor: f = W h, so f·e = h·(Wᵀe) and
        |f|² = hᵀ(WᵀW)h."""
        h = self.trunk(image)  # [N, c, h, w]
        w = self.head.weight[:, :, 0, 0]  # [D, c]
        projected = labels @ w  # [K, c]
        gram = w.t() @ w  # [c, c]
        dots = torch.einsum("kc,nchw->nkhw", projected, h)
        norm2 = (h * torch.einsum("cd,ndhw->nchw", gram, h)).sum(1).clamp_min(1e-12)
        return dots / norm2.sqrt().unsqueeze(1) / temperature
