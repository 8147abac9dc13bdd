#!/usr/bin/python3
"""PyTorch reference of gap-train-policy's training step, for `gap-bench train`.

Mirrors trainer/policy/src/model.cpp module for module (same layers, shapes, GroupNorm,
post-norm transformer layers, GAP hook on the proprioceptive features, Adam with two
parameter groups) and times the same step on the same synthetic batch shape, so the
samples/s of the two can be compared as a ratio. Debian's python3-torch 1.13.

usage: reference_train.py --preset cpu-small|paper --batch B --steps N --threads T [--dense blas|onednn]
       reference_train.py --data DIR --epochs E --workers W [--resize once|per_sample] ...
prints one JSON object: {"samples_per_s": ..., "params": ..., ...}

Without --data: the step on one random batch held in memory (kernels and per-step overhead).
With --data: whole epochs over the train split of a gap dataset on disk (docs/dataset-format.md),
as a PyTorch engineer would write them: a map-style Dataset over numpy.memmap arrays, a
DataLoader with W persistent worker processes (shuffle, drop_last, batch B), each sample's
history padded at the episode start, states and the chunk normalised, the chunk relative to the
current position, and the random-shift augmentation (the same shift for a sample's H frames,
replicated borders) as gap-train-policy's loader does. Frames are resized to the network
input once at start-up (--resize once: what gap-train-policy does) or in the workers per
sample (--resize per_sample: F.interpolate area, the usual transform). Epoch CPU time counts
the main process and its workers (/proc).

--dense blas (default, the reference): stock nn.Linear and nn.TransformerEncoderLayer, i.e. the
build's BLAS. --dense onednn: every dense layer as model.cpp's dense() computes it (a 1x1
convolution, oneDNN, for >= 16 rows on the CPU) and the encoder layer op for op as
model.cpp's encoder_layer_forward, to compare the two languages with the same kernels.
"""
import argparse
import json
import math
import os
import time

import numpy as np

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


STATE_FLOOR = np.array([0.01, 0.01, 0.01, 0.05, 0.05, 0.05, 0.05], dtype=np.float32)
ACTION_FLOOR = np.array([0.01, 0.01, 0.01, 0.025, 0.025, 0.025, 0.025, 0.05], dtype=np.float32)


class GapDataset(torch.utils.data.Dataset):
    """The train split of a gap dataset directory: (images u8 [H*C*h*w*3], state [H][7], target [L][8], rho)."""

    def __init__(self, root, size, H, shift, resize):
        with open(os.path.join(root, "manifest.json")) as f:
            man = json.load(f)
        n, L = man["num_samples"], man["horizon"]
        mm = lambda name, dt, shape: np.memmap(os.path.join(root, name), dtype=dt, mode="r").reshape(shape)
        self.state = mm("state.f32", "<f4", (n, 7))
        self.action = mm("action.f32", "<f4", (n, L, 8))
        self.rho = mm("rho.f32", "<f4", (n,))
        self.cams = []
        for c in man["cameras"]:
            self.cams.append(mm(c["file"], "u1", (n, c["height"], c["width"], 3)))
        self.start = np.zeros(n, dtype=np.int64)
        self.index = []
        for e in man["episodes"]:
            self.start[e["start"]:e["start"] + e["length"]] = e["start"]
            if e["split"] == "train":
                self.index.extend(range(e["start"], e["start"] + e["length"]))
        self.index = np.array(self.index, dtype=np.int64)
        self.H, self.L, self.size, self.shift, self.resize = H, L, size, shift, resize
        tr = self.index
        self.s_mean = self.state[tr].mean(0)
        self.s_std = np.maximum(self.state[tr].std(0), STATE_FLOOR)
        rel = self.action[tr].copy()
        rel[:, :, :3] -= self.state[tr][:, None, :3]
        self.q_ref = rel[0, 0, 3:7].copy()
        rel[:, :, 3:7] *= np.where((rel[:, :, 3:7] * self.q_ref).sum(-1, keepdims=True) < 0, -1.0, 1.0)
        self.a_mean = rel.reshape(-1, 8).mean(0)
        self.a_std = np.maximum(rel.reshape(-1, 8).std(0), ACTION_FLOOR)
        if resize == "once":  # every frame at the network size, once (shared with the workers by fork)
            self.cams = [self._resize(c, np.arange(n)) for c in self.cams]

    def _resize(self, cam, rows):
        x = torch.from_numpy(np.ascontiguousarray(cam[rows])).permute(0, 3, 1, 2).float()
        if x.shape[-1] != self.size:
            x = F.interpolate(x, size=(self.size, self.size), mode="area")
        return x.round_().clamp_(0, 255).to(torch.uint8).permute(0, 2, 3, 1).contiguous().numpy()

    def __len__(self):
        return len(self.index)

    def __getitem__(self, k):
        i = int(self.index[k])
        hist = np.maximum(self.start[i], i - (self.H - 1) + np.arange(self.H))
        state = (self.state[hist] - self.s_mean) / self.s_std
        a = np.array(self.action[i])
        a[:, :3] -= self.state[i, :3]
        a[:, 3:7] *= np.where((a[:, 3:7] * self.q_ref).sum(-1, keepdims=True) < 0, -1.0, 1.0)
        target = (a - self.a_mean) / self.a_std
        s, h = self.shift, self.size
        frames = []
        for cam in self.cams:
            f = cam[hist] if self.resize == "once" else self._resize(cam, hist)
            if s > 0:
                dy, dx = np.random.randint(-s, s + 1, size=2)
                f = np.pad(f, ((0, 0), (s, s), (s, s), (0, 0)), mode="edge")[:, s + dy:s + dy + h, s + dx:s + dx + h]
            frames.append(f)
        images = np.stack(frames, 1)  # [H][C][h][w][3]
        return (torch.from_numpy(images.reshape(-1)), torch.from_numpy(state.astype(np.float32)),
                torch.from_numpy(target.astype(np.float32)), float(self.rho[i]))


def children_cpu_seconds():
    """utime + stime of this process's live children (the DataLoader workers), from /proc."""
    me, total, tick = os.getpid(), 0.0, os.sysconf("SC_CLK_TCK")
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == me:
            total += (int(fields[11]) + int(fields[12])) / tick
    return total


def run_epochs(a, c, net, opt):
    H, s = 5, c["image"]
    t0 = time.perf_counter()
    ds = GapDataset(a.data, s, H, a.shift if a.shift >= 0 else max(1, round(4 * s / 96)), a.resize)
    loader = torch.utils.data.DataLoader(ds, batch_size=a.batch, shuffle=True, drop_last=True,
                                         num_workers=a.workers, persistent_workers=a.workers > 0)
    setup_s = time.perf_counter() - t0
    epochs = []
    for _ in range(a.epochs):
        t0, c0, w0 = time.perf_counter(), time.process_time(), children_cpu_seconds()
        n = 0
        for images, state, action, rho in loader:
            opt.zero_grad()
            coef = (1.0 - 0.3 * rho.float()).clamp(0.0, 1.0)
            loss = F.mse_loss(net(images, state, coef), action)
            loss.backward()
            opt.step()
            n += images.shape[0]
        dt, cpu = time.perf_counter() - t0, time.process_time() - c0
        wcpu = children_cpu_seconds() - w0
        epochs.append({"seconds": dt, "cpu_seconds": cpu + wcpu, "main_cpu_seconds": cpu, "worker_cpu_seconds": wcpu,
                       "samples": n, "samples_per_s": n / dt, "loss_last": loss.item()})
        if a.save:  # a checkpoint per epoch, as gap-train-policy writes one (not timed on either side)
            torch.save({"model": net.state_dict(), "optim": opt.state_dict()}, a.save + ".tmp")
            os.replace(a.save + ".tmp", a.save)
    return {"setup_s": setup_s, "train_samples": len(ds), "epochs": epochs}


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
    ap.add_argument("--data", default="", help="a gap dataset directory: time whole epochs over its train split")
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2, help="DataLoader worker processes")
    ap.add_argument("--resize", default="once", choices=["once", "per_sample"])
    ap.add_argument("--save", default="", help="epochs: write model + optimiser state here after each epoch")
    ap.add_argument("--shift", type=int, default=-1, help="random shift [px]; -1: 4 px per 96 px, as gap-train-policy")
    a = ap.parse_args()
    global DENSE
    DENSE = a.dense
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    c = PRESETS[a.preset]
    H, L, B, C, s = 5, 9, a.batch, a.cameras, c["image"]
    if a.data:  # the network's chunk length and cameras are the dataset's
        with open(os.path.join(a.data, "manifest.json")) as f:
            man = json.load(f)
        L, C = man["horizon"], len(man["cameras"])
    net = Policy(c, C, H, L)
    pp = set(id(p) for p in net.proprio_parameters())
    main_params = [p for p in net.parameters() if id(p) not in pp]
    opt = torch.optim.Adam([{"params": main_params}, {"params": net.proprio_parameters()}], lr=3e-4)
    if a.data:
        net.train()
        r = run_epochs(a, c, net, opt)
        r.update({"preset": a.preset, "batch": B, "threads": a.threads, "workers": a.workers, "resize": a.resize,
                  "params": sum(p.numel() for p in net.parameters()), "dense": a.dense, "torch": torch.__version__})
        print(json.dumps(r))
        return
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
