"""uNetXST-style BEV network (Cam2BEV), sized for CPU training; exported as a static ONNX graph.

Graph inputs: front, rear, left, right [1,10,h,w] (one-hot camera classes) and homographies
[4,3,3] (normalized BEV -> normalized camera, CAMERAS order). Output: logits [1,10,h,w].

The four cameras run as a batch of 4 through one shared encoder (one weight set sees 4x the
data, and each level is a single batched conv). Per level l (size h/2^l x w/2^l):
  encoder  conv3x3(stride 2 for l > 0)+ReLU, conv3x3+ReLU
  warp     GridSample(feature, grid(H, level)), align_corners=False, bilinear, zeros
  attend   windowed multi-head self-attention block (pre-norm, MLP with GELU, residuals)
  fuse     the 4 warped maps -> [1, 4C, .] (camera-major channels) -> conv3x3+ReLU -> C
Decoder: from the deepest fused map, ConvTranspose(3, stride 2)+ReLU, + fused map of the level
above, conv3x3+ReLU; 1x1 classifier at full size.

Options (config keys, all off in the first models):
  in_factor 2  the cameras come in at 2x the BEV grid (e.g. 128x256 for a 64x128 grid); a stem
               conv3x3 stride 2 + ReLU (10 -> 10 + stem channels) brings them to the level-0 size,
               so the network sees the detail a 64x128 camera image loses (a person is ~1 pixel);
  ipm_skip     the raw one-hot cameras, warped straight onto the output grid (the IPM image, 4 x 10
               channels), are concatenated to the inputs of the last decoder conv and of the
               classifier: the flat classes the IPM reads from the camera pixel need not survive
               the encoder.
Both are added function-preserving by `grow_state` (identity stem, zero weights on the new
channels), so a trained model warm-starts at its own score.

All reshapes use Python ints fixed at construction, so the traced graph has no Shape chains.
"""

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

# z of H.[x, y, 1] is the depth of the ground point in front of the camera; a cell at or behind
# the camera plane gets z = EPS, which throws x/z, y/z far outside [-1, 1] so GridSample's
# zeros padding reads 0 there.
Z_EPS = 1e-6


def bev_cell_centres(h, w):
    """[h*w, 3] normalized (x, y, 1) of the BEV cell centres (align_corners=False), row-major."""
    ys = (torch.arange(h, dtype=torch.float64) * 2 + 1) / h - 1
    xs = (torch.arange(w, dtype=torch.float64) * 2 + 1) / w - 1
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    return torch.stack([gx, gy, torch.ones_like(gx)], -1).reshape(h * w, 3).float()


def ipm_grid(h_t, centres, h, w):
    """Sampling grid [4,h,w,2] from transposed homographies h_t [4,3,3] (= H^T).

    ONNX: MatMul(centres, H^T) -> Slice z (2:3) -> Clip(min=EPS) ; Slice xy (0:2) -> Div -> Reshape.
    """
    p = torch.matmul(centres, h_t)  # [4, h*w, 3]
    z = torch.clamp(p[:, :, 2:3], min=Z_EPS)
    xy = p[:, :, 0:2] / z
    return xy.reshape(4, h, w, 2)


def warp(feat, h_t, centres, h, w):
    grid = ipm_grid(h_t, centres, h, w)
    return F.grid_sample(feat, grid, mode="bilinear", padding_mode="zeros", align_corners=False)


class WindowBlock(nn.Module):
    """Pre-norm transformer block over non-overlapping win x win windows of a [B,C,H,W] map."""

    def __init__(self, c, heads, win, hw, batch=4, mlp_ratio=2):
        super().__init__()
        self.c, self.heads, self.win = c, heads, win
        self.b, (self.h, self.w) = batch, hw
        assert self.h % win == 0 and self.w % win == 0 and c % heads == 0
        self.scale = 1.0 / math.sqrt(c // heads)
        self.norm1 = nn.LayerNorm(c)
        self.q = nn.Linear(c, c)
        self.k = nn.Linear(c, c)
        self.v = nn.Linear(c, c)
        self.proj = nn.Linear(c, c)
        self.norm2 = nn.LayerNorm(c)
        self.fc1 = nn.Linear(c, c * mlp_ratio)
        self.fc2 = nn.Linear(c * mlp_ratio, c)

    def forward(self, x, b=None):
        # b is a Python int (the export's static batch of 4 cameras unless given), so the
        # traced graph has constant shapes
        b = self.b if b is None else b
        c, h, w, s = self.c, self.h, self.w, self.win
        nh, nw, hd = h // s, w // s, c // self.heads
        n, t = b * nh * nw, s * s
        # [B,C,H,W] -> windows [B*nh*nw, s*s, C]
        tok = x.reshape(b, c, nh, s, nw, s).permute(0, 2, 4, 3, 5, 1).reshape(n, t, c)
        y = self.norm1(tok)

        def heads(z):
            return z.reshape(n, t, self.heads, hd).permute(0, 2, 1, 3)  # [n, heads, t, hd]

        q, k, v = heads(self.q(y)), heads(self.k(y)), heads(self.v(y))
        a = torch.softmax(torch.matmul(q, k.transpose(2, 3)) * self.scale, dim=-1)
        o = torch.matmul(a, v).permute(0, 2, 1, 3).reshape(n, t, c)
        tok = tok + self.proj(o)
        tok = tok + self.fc2(F.gelu(self.fc1(self.norm2(tok))))
        return tok.reshape(b, nh, nw, s, s, c).permute(0, 5, 1, 3, 2, 4).reshape(b, c, h, w)


def conv_relu(cin, cout, stride=1):
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1), nn.ReLU(inplace=True))


class UNetXST(nn.Module):
    def __init__(self, h=64, w=128, filters=(16, 32, 64, 128), n_in=10, n_out=10, win=4, head_dim=16,
                 in_factor=1, stem=0, ipm_skip=False):
        super().__init__()
        self.h, self.w, self.filters, self.win = h, w, tuple(filters), win
        assert in_factor in (1, 2)
        self.in_factor, self.ipm_skip, self.n_in = in_factor, bool(ipm_skip), n_in
        self.in_h, self.in_w = h * in_factor, w * in_factor
        levels = len(filters)
        assert h % (2 ** (levels - 1) * win) == 0 and w % (2 ** (levels - 1) * win) == 0
        self.sizes = [(h >> l, w >> l) for l in range(levels)]
        enc, att, fuse = [], [], []
        cin = n_in
        self.stem = None
        if in_factor == 2:
            self.stem = conv_relu(n_in, n_in + stem, 2)
            cin = n_in + stem
        for l, c in enumerate(filters):
            enc.append(nn.Sequential(conv_relu(cin, c, 1 if l == 0 else 2), conv_relu(c, c)))
            att.append(WindowBlock(c, max(1, c // head_dim), win, self.sizes[l]))
            fuse.append(conv_relu(4 * c, c))
            cin = c
        self.enc, self.att, self.fuse = nn.ModuleList(enc), nn.ModuleList(att), nn.ModuleList(fuse)
        self.up = nn.ModuleList(
            nn.ConvTranspose2d(filters[l + 1], filters[l], 3, 2, 1, output_padding=1) for l in range(levels - 1)
        )
        skip = 4 * n_in if self.ipm_skip else 0
        self.dec = nn.ModuleList(conv_relu(filters[l] + (skip if l == 0 else 0), filters[l]) for l in range(levels - 1))
        self.cls = nn.Conv2d(filters[0] + skip, n_out, 1)
        for l, (hl, wl) in enumerate(self.sizes):
            self.register_buffer(f"centres{l}", bev_cell_centres(hl, wl), persistent=False)

    def forward(self, front, rear, left, right, homographies):
        x = torch.cat([front, rear, left, right], 0)  # [4, 10, h, w], batch = camera
        h_t = homographies.transpose(1, 2)
        ipm = None
        if self.ipm_skip:
            ipm = warp(x, h_t, self.centres0, self.h, self.w).reshape(1, 4 * self.n_in, self.h, self.w)
        if self.stem is not None:
            x = self.stem(x)
        fused = []
        for l, (hl, wl) in enumerate(self.sizes):
            x = self.enc[l](x)
            bev = self.att[l](warp(x, h_t, getattr(self, f"centres{l}"), hl, wl))
            # [4, C, hl, wl] -> [1, 4C, hl, wl] is the channel concat of the cameras in order
            fused.append(self.fuse[l](bev.reshape(1, 4 * self.filters[l], hl, wl)))
        return self.decode(fused, ipm)

    def decode(self, fused, ipm):
        d = fused[-1]
        for l in range(len(self.sizes) - 2, -1, -1):
            d = F.relu(self.up[l](d)) + fused[l]
            if l == 0 and ipm is not None:
                d = torch.cat([d, ipm], 1)
            d = self.dec[l](d)
        if ipm is not None:
            d = torch.cat([d, ipm], 1)
        return self.cls(d)

    def forward_batch(self, cams, homographies):
        """Training path: cams [B,4,10,h,w] -> logits [B,10,h,w] (same weights, same maths)."""
        b = cams.shape[0]
        x = cams.transpose(0, 1).reshape(4 * b, *cams.shape[2:])  # camera-major: [4B, 10, h, w]
        h_t = homographies.transpose(1, 2)
        ipm = None
        if self.ipm_skip:
            grid = ipm_grid(h_t, self.centres0, self.h, self.w).repeat_interleave(b, 0)
            ipm = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
            ipm = ipm.reshape(4, b, self.n_in, self.h, self.w).transpose(0, 1).reshape(b, 4 * self.n_in, self.h, self.w)
        if self.stem is not None:
            x = self.stem(x)
        fused = []
        for l, (hl, wl) in enumerate(self.sizes):
            x = self.enc[l](x)
            c = self.filters[l]
            grid = ipm_grid(h_t, getattr(self, f"centres{l}"), hl, wl)  # [4, hl, wl, 2]
            grid = grid.repeat_interleave(b, 0)  # camera-major, like x
            w_ = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
            bev = self.att[l](w_, 4 * b)
            # [4B, C, ..] camera-major -> [B, 4C, ..] with camera-major channels
            bev = bev.reshape(4, b, c, hl, wl).transpose(0, 1).reshape(b, 4 * c, hl, wl)
            fused.append(self.fuse[l](bev))
        return self.decode(fused, ipm)


def build(cfg):
    """The network of a checkpoint / metadata config (older configs lack the option keys)."""
    return UNetXST(cfg["h"], cfg["w"], tuple(cfg["filters"]), win=cfg["win"], in_factor=cfg.get("in_factor", 1),
                   stem=cfg.get("stem", 0), ipm_skip=cfg.get("ipm_skip", False))


def grow_state(model, old):
    """Load state dict `old` (a smaller config) into `model`, function-preserving: tensors of equal
    shape are copied; a conv whose input grew keeps its weights on the leading channels and gets
    zeros on the new ones; a new stem is the identity on the n_in class channels (centre tap 1;
    ReLU passes one-hot values) with its extra channels left at their random init; the extra
    channels feed the next conv through zero weights, so they start silent."""
    new = model.state_dict()
    for k, v in new.items():
        if k in old and old[k].shape == v.shape:
            new[k] = old[k].clone()
        elif k in old and v.dim() == 4 and old[k].shape[0] == v.shape[0] and old[k].shape[2:] == v.shape[2:]:
            t = torch.zeros_like(v)
            t[:, : old[k].shape[1]] = old[k]
            new[k] = t
        elif k.startswith("stem."):  # weight [n_in + stem, n_in, 3, 3] or bias
            t = v.clone()
            t[: model.n_in] = 0
            if t.dim() == 4:
                for c in range(model.n_in):
                    t[c, c, 1, 1] = 1.0
            new[k] = t
        elif k in old:
            raise ValueError(f"cannot grow {k}: {tuple(old[k].shape)} -> {tuple(v.shape)}")
    model.load_state_dict(new)


def count_params(m):
    return sum(p.numel() for p in m.parameters())


def flops_per_frame(m):
    """Multiply-adds x 2 of convs, transposed convs, linears and attention matmuls (one frame)."""
    total = 0
    hooks = []

    def conv_hook(mod, inp, out):
        nonlocal total
        if isinstance(mod, nn.Conv2d):
            total += 2 * out.numel() * mod.weight[0].numel()
        else:  # ConvTranspose: every input pixel scatters Cin x Cout x k x k
            total += 2 * inp[0].numel() * mod.weight.shape[1] * mod.weight[0, 0].numel()

    def lin_hook(mod, inp, out):
        nonlocal total
        total += 2 * out.numel() * mod.in_features

    def att_hook(mod, inp, out):
        nonlocal total
        b, c, h, w = inp[0].shape
        total += 2 * 2 * b * h * w * (mod.win * mod.win) * c  # QK^T and AV

    for mod in m.modules():
        if isinstance(mod, (nn.Conv2d, nn.ConvTranspose2d)):
            hooks.append(mod.register_forward_hook(conv_hook))
        elif isinstance(mod, nn.Linear):
            hooks.append(mod.register_forward_hook(lin_hook))
        elif isinstance(mod, WindowBlock):
            hooks.append(mod.register_forward_hook(att_hook))
    cams = [torch.zeros(1, 10, m.in_h, m.in_w) for _ in range(4)]
    with torch.no_grad():
        m(*cams, torch.eye(3).expand(4, 3, 3).contiguous())
    for hk in hooks:
        hk.remove()
    return total
