#!/usr/bin/python3
"""PyTorch reference of gap-train-policy's training step, for `gap-bench train`.

Mirrors trainer/policy/src/model.cpp module for module (same layers, shapes, GroupNorm,
post-norm transformer layers, GAP hook on the proprioceptive features, Adam with two
parameter groups) and times the same step on the same synthetic batch shape, so the
samples/s of the two can be compared as a ratio. Debian's python3-torch 1.13.

usage: reference_train.py --preset cpu-small|paper --batch B --steps N --threads T [--dense blas|onednn]
prints one JSON object: {"samples_per_s": ..., "params": ..., ...}

--dense blas (default, the reference): stock nn.Linear and nn.TransformerEncoderLayer, i.e. the
build's BLAS. --dense onednn: every dense layer as model.cpp's dense() computes it (a 1x1
convolution, oneDNN, for >= 16 rows on the CPU) and the encoder layer op for op as
model.cpp's encoder_layer_forward, to compare the two languages with the same kernels.
"""
import argparse
import json
import math
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

PRESETS = {
    # Keep in step with trainer/policy/src/config.cpp.
    "cpu-small": dict(image=32, encoder="convnet", conv=[8, 16, 32], feature=64, d=64, layers=4,
                      heads=4, ff=128, dropout=0.0, ph=64, hh=128, groups=8),
    "paper": dict(image=96, encoder="resnet18", conv=[], feature=512, d=256, layers=4, heads=8,
                  ff=1024, dropout=0.1, ph=256, hh=512, groups=32),
}


DENSE = "blas"


def dense(x, weight, bias):
    """model.cpp's dense(): y = x W^T + b, as a 1x1 convolution for >= 16 rows on the CPU."""
    k, o = x.shape[-1], weight.shape[0]
    rows = x.numel() // k if k else 0
    if x.device.type == "cpu" and x.dtype == torch.float32 and rows >= 16 and torch.backends.mkldnn.is_available() \
            and torch._C._get_mkldnn_enabled():
        return F.conv2d(x.reshape(rows, k, 1, 1), weight.view(o, k, 1, 1), bias).view(*x.shape[:-1], o)
    return F.linear(x, weight, bias)


def lin(m, x):
    return m(x) if DENSE == "blas" else dense(x, m.weight, m.bias)


def seq(s, x):
    if DENSE == "blas":
        return s(x)
    for m in s:
        x = dense(x, m.weight, m.bias) if isinstance(m, nn.Linear) else m(x)
    return x


def encoder_layer_forward(l, x):
    """model.cpp's encoder_layer_forward: nn.TransformerEncoderLayer's training path, with dense()."""
    S, N, E = x.shape
    a = l.self_attn
    h_, hd = a.num_heads, E // a.num_heads
    drop = l.training and l.dropout.p > 0
    q, k, v = dense(x, a.in_proj_weight, a.in_proj_bias).chunk(3, -1)
    q = q.contiguous().view(S, N * h_, hd).transpose(0, 1)
    k = k.contiguous().view(S, N * h_, hd).transpose(0, 1)
    v = v.contiguous().view(S, N * h_, hd).transpose(0, 1)
    w = torch.softmax(torch.bmm(q / math.sqrt(hd), k.transpose(-2, -1)), -1)
    if l.training and a.dropout > 0:
        w = F.dropout(w, a.dropout)
    o = torch.bmm(w, v).transpose(0, 1).contiguous().view(S * N, E)
    o = dense(o, a.out_proj.weight, a.out_proj.bias).view(S, N, E)
    if drop:
        o = F.dropout(o, l.dropout.p)
    y = l.norm1(x + o)
    h = F.relu(dense(y, l.linear1.weight, l.linear1.bias))
    if drop:
        h = F.dropout(h, l.dropout.p)
    h = dense(h, l.linear2.weight, l.linear2.bias)
    if drop:
        h = F.dropout(h, l.dropout.p)
    return l.norm2(y + h)


def groups_for(ch, want):
    g = min(want, ch)
    while ch % g:
        g -= 1
    return g


def conv_gn_relu(i, o, k, s, g):
    return [nn.Conv2d(i, o, k, stride=s, padding=k // 2, bias=False), nn.GroupNorm(groups_for(o, g), o), nn.ReLU()]


class BasicBlock(nn.Module):
    def __init__(self, i, o, s, g):
        super().__init__()
        self.conv1 = nn.Conv2d(i, o, 3, stride=s, padding=1, bias=False)
        self.gn1 = nn.GroupNorm(groups_for(o, g), o)
        self.conv2 = nn.Conv2d(o, o, 3, stride=1, padding=1, bias=False)
        self.gn2 = nn.GroupNorm(groups_for(o, g), o)
        self.down = None
        if s != 1 or i != o:
            self.down = nn.Sequential(nn.Conv2d(i, o, 1, stride=s, bias=False), nn.GroupNorm(groups_for(o, g), o))

    def forward(self, x):
        y = F.relu(self.gn1(self.conv1(x)))
        y = self.gn2(self.conv2(y))
        return F.relu(y + (self.down(x) if self.down is not None else x))


class Encoder(nn.Module):
    def __init__(self, c):
        super().__init__()
        g = c["groups"]
        layers = []
        if c["encoder"] == "resnet18":
            layers += conv_gn_relu(3, 64, 7, 2, g)
            layers.append(nn.MaxPool2d(3, stride=2, padding=1))
            i = 64
            for s, w in enumerate([64, 128, 256, 512]):
                layers += [BasicBlock(i, w, 1 if s == 0 else 2, g), BasicBlock(w, w, 1, g)]
                i = w
            layers.append(nn.AdaptiveAvgPool2d(1))
            flat = 512
        else:
            i, h = 3, c["image"]
            for ch in c["conv"]:
                layers += conv_gn_relu(i, ch, 3, 2, g)
                i, h = ch, (h + 1) // 2
            flat = i * h * h
        self.body = nn.Sequential(*layers)
        self.out = nn.Linear(flat, c["feature"])

    def forward(self, x):
        return F.relu(lin(self.out, self.body(x).flatten(1)))


def mlp3(i, h, o):
    return nn.Sequential(nn.Linear(i, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU(), nn.Linear(h, o))


class Temporal(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.layers = nn.ModuleList([nn.TransformerEncoderLayer(c["d"], c["heads"], c["ff"], c["dropout"])
                                     for _ in range(c["layers"])])

    def forward(self, x):
        for l in self.layers:
            x = l(x) if DENSE == "blas" else encoder_layer_forward(l, x)
        return x


class Policy(nn.Module):
    """Method gap, fusion concat: the configuration the C++ benchmark times."""

    def __init__(self, c, cams, H, L):
        super().__init__()
        d = c["d"]
        self.c, self.C, self.H, self.L = c, cams, H, L
        self.encoder = Encoder(c)
        self.vproj = nn.Linear(c["feature"], d)
        self.cam_embed = nn.Parameter(torch.randn(cams, d) * 0.02)
        self.vtime_embed = nn.Parameter(torch.randn(H, d) * 0.02)
        self.vtrans = Temporal(c)
        self.pmlp = mlp3(7, c["ph"], d)
        self.ptime_embed = nn.Parameter(torch.randn(H, d) * 0.02)
        self.ptrans = Temporal(c)
        self.head = mlp3(2 * d, c["hh"], L * 8)

    def proprio_parameters(self):
        return list(self.pmlp.parameters()) + [self.ptime_embed] + list(self.ptrans.parameters())

    def forward(self, images, state, coef):
        B, H, C, d, s = images.shape[0], self.H, self.C, self.c["d"], self.c["image"]
        # Contiguous NCHW before the float copy (as model.cpp): the permuted view is channels_last,
        # on which 1.13's GroupNorm and convolution backward are several times slower.
        x = images.reshape(B * H * C, s, s, 3).permute(0, 3, 1, 2).contiguous().float().div_(255.0).sub_(0.5).div_(0.25)
        f = lin(self.vproj, self.encoder(x)).reshape(B, H, C, d)
        tok = f + self.cam_embed.reshape(1, 1, C, d) + self.vtime_embed.reshape(1, H, 1, d)
        tok = self.vtrans(tok.reshape(B, H * C, d).transpose(0, 1))
        zv = tok[(H - 1) * C:H * C].mean(0)
        p = seq(self.pmlp, state) + self.ptime_embed.reshape(1, H, d)
        zs = self.ptrans(p.transpose(0, 1))[H - 1]
        c = coef.reshape(B, 1)
        zs.register_hook(lambda g: g * c)  # GAP, per sample
        return seq(self.head, torch.cat([zv, zs], 1)).reshape(B, self.L, 8)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="cpu-small")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--warmup", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--cameras", type=int, default=2)
    ap.add_argument("--dense", default="blas", choices=["blas", "onednn"])
    ap.add_argument("--profile", default="", help="chrome trace of the autograd profiler over the steps")
    a = ap.parse_args()
    global DENSE
    DENSE = a.dense
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    c = PRESETS[a.preset]
    H, L, B, C, s = 5, 9, a.batch, a.cameras, c["image"]
    net = Policy(c, C, H, L)
    pp = set(id(p) for p in net.proprio_parameters())
    main_params = [p for p in net.parameters() if id(p) not in pp]
    opt = torch.optim.Adam([{"params": main_params}, {"params": net.proprio_parameters()}], lr=3e-4)
    g = torch.Generator().manual_seed(1)
    images = torch.randint(0, 256, (B, H * C * s * s * 3), dtype=torch.uint8, generator=g)
    state = torch.randn(B, H, 7, generator=g)
    action = torch.randn(B, L, 8, generator=g)
    rho = torch.rand(B, generator=g)
    net.train()

    def step():
        opt.zero_grad()
        coef = (1.0 - 0.3 * rho).clamp(0.0, 1.0)
        loss = F.mse_loss(net(images, state, coef), action)
        loss.backward()
        opt.param_groups[1]["lr"] = 3e-4
        opt.step()
        return loss.item()

    for _ in range(a.warmup):
        step()
    if a.profile:
        with torch.autograd.profiler.profile(use_kineto=False) as prof:
            for _ in range(a.steps):
                step()
        prof.export_chrome_trace(a.profile)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(a.steps):
        step()
    dt, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(json.dumps({"preset": a.preset, "batch": B, "steps": a.steps, "threads": a.threads,
                      "seconds": dt, "cpu_seconds": cpu, "samples_per_s": B * a.steps / dt,
                      "samples_per_cpu_s": B * a.steps / cpu,
                      "params": sum(p.numel() for p in net.parameters()),
                      "dense": a.dense, "torch": torch.__version__}))


if __name__ == "__main__":
    main()
