#!/usr/bin/python3
"""Test oracle: the LAF-Net forward pass written out functionally from a state dict.

An independent, deliberately plain implementation (torch.nn.functional on the state dict's
tensors, the sampling grid filled offset by offset) of LAF-Net as the SEDNet authors ran it,
described in examples/sednet/src/lafnet.hpp.

usage: lafnet_reference.py [--break-vertical-step] [--resave OUT_WEIGHTS] WEIGHTS CASE OUT
  WEIGHTS  a plain state-dict file (torch.save(model.state_dict()) or ours)
  CASE     torch.save dict: cost [B,D,H,W], disp [B,1,H,W], image [B,3,H,W], training (bool)
  OUT      written with torch.save: {'confidence': [B,1,H,W]}
  --break-vertical-step  multiply the vertical offsets by the pixel step (a deliberately wrong
                         oracle: the test checks that it disagrees)
  --resave OUT_WEIGHTS   first scale every float weight by 1.01 and torch.save the state dict
                         (an OrderedDict, as the reference does) to OUT_WEIGHTS, then use it
"""
import collections
import sys

import torch
import torch.nn.functional as F

EPS = 1e-5  # BatchNorm default


class Laf:
    def __init__(self, sd, training, break_vertical_step):
        self.sd = sd
        self.training = training
        self.break_vertical_step = break_vertical_step

    def conv(self, name, x, stride=1):
        w = self.sd[name + ".weight"]
        padding = w.shape[-1] // 2 if stride == 1 else 0
        return F.conv2d(x, w, self.sd[name + ".bias"], stride, padding)

    def bn(self, name, x):
        return F.batch_norm(x, self.sd[name + ".running_mean"].clone(), self.sd[name + ".running_var"].clone(),
                            self.sd[name + ".weight"], self.sd[name + ".bias"], self.training, 0.1, EPS)

    def cbr(self, conv, bn, x, stride=1):
        return F.relu(self.bn(bn, self.conv(conv, x, stride)))

    def grid(self, s):
        b, _, h, w = s.shape
        g = torch.zeros(b, 3 * h, 3 * w, 2, dtype=s.dtype)
        gx = torch.linspace(-1, 1, w, dtype=s.dtype)
        gy = torch.linspace(-1, 1, h, dtype=s.dtype)
        step = 2.0 / (w - 1)
        vertical = 2.0 / (h - 1) if self.break_vertical_step else 1.0
        for i in (-1, 0, 1):
            for j in (-1, 0, 1):
                g[:, 1 + i::3, 1 + j::3, 0] = gx[None, None, :] + j * step * s[:, 0]
                g[:, 1 + i::3, 1 + j::3, 1] = gy[None, :, None] + i * vertical * s[:, 0]
        return g

    def forward(self, cost, disp, image):
        x = cost / torch.sqrt(torch.sum(cost ** 2, 1, keepdim=True) + 1e-6)
        x = F.softmax(-100 * x, 1)
        x = torch.sort(x, 1, descending=True)[0][:, :7]
        feats, atts = [], []
        for name, inp in (("cost", x), ("disp", disp), ("imag", image)):
            f = self.cbr(name + "_conv1", name + "_bn1", inp)
            f = self.cbr(name + "_conv2", name + "_bn2", f)
            f = self.cbr(name + "_conv3", name + "_bn3", f)
            a = self.cbr(name + "_att_conv1", name + "_att_bn1", f)
            atts.append(self.bn(name + "_att_bn2", self.conv(name + "_att_conv2", a)))
            feats.append(f)
        att = F.softmax(torch.cat(atts, 1), 1)
        feat = torch.cat([f * att[:, k:k + 1] for k, f in enumerate(feats)], 1)
        feat = self.cbr("embed_conv1", "embed_bn1", feat)
        s = self.cbr("scale_conv1", "scale_bn1", feat)
        s = self.cbr("scale_conv2", "scale_bn2", s)
        s = 2 * torch.sigmoid(self.bn("scale_bn3", self.conv("scale_conv3", s)))
        warped = F.grid_sample(feat, self.grid(s), mode="bilinear", padding_mode="zeros", align_corners=False)
        feat = self.cbr("embed_conv2", "embed_bn2", warped, stride=3)
        out = torch.full_like(disp, 0.5)
        for k in (1, 2, 3):
            h = self.cbr("fusion_conv1", f"fusion_bn1_iter{k}", torch.cat([feat, out], 1))
            h = self.cbr("fusion_conv2", f"fusion_bn2_iter{k}", h)
            out = torch.sigmoid(self.bn(f"fusion_bn3_iter{k}", self.conv("fusion_conv3", h)))
        return out


def main():
    args = sys.argv[1:]
    break_vertical_step = "--break-vertical-step" in args
    args = [a for a in args if a != "--break-vertical-step"]
    resave = None
    if "--resave" in args:
        i = args.index("--resave")
        resave = args[i + 1]
        del args[i:i + 2]
    assert len(args) == 3, __doc__
    weights_path, case_path, out_path = args
    torch.set_num_threads(2)
    sd = torch.load(weights_path, map_location="cpu")
    if resave:
        sd = collections.OrderedDict(
            (k, v * 1.01 if v.is_floating_point() and "running_var" not in k else v.clone()) for k, v in sd.items())
        # What nn.Module.state_dict() attaches: per-module versions (BatchNorm is version 2).
        sd._metadata = collections.OrderedDict([("", {"version": 1})] + [
            (k.rsplit(".", 1)[0], {"version": 2 if "_bn" in k else 1}) for k in sd if k.endswith(".weight")])
        torch.save(sd, resave)
    case = torch.load(case_path, map_location="cpu")
    net = Laf(sd, bool(case["training"]), break_vertical_step)
    with torch.no_grad():
        confidence = net.forward(case["cost"], case["disp"], case["image"])
    torch.save({"confidence": confidence.contiguous()}, out_path)


if __name__ == "__main__":
    main()
