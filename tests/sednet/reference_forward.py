#!/usr/bin/python3
"""Test oracle: the GwcNet / SEDNet forward pass written out functionally from a state dict.

An independent, deliberately plain implementation (torch.nn.functional on the checkpoint's
tensors, cost volumes filled slice by slice) of the SEDNet architecture (GwcNet with the
uncertainty decoder, as the paper and examples/sednet/README_model.md describe it) and the
reference trainer's eval/train outputs. Channel widths come from the tensors, so the
reduced-width variant runs too.

usage: reference_forward.py CHECKPOINT CASE OUT [CHECKPOINT CASE OUT ...]
  CHECKPOINT  our save_model_checkpoint file ({'epoch', 'model'})
  CASE        torch.save/pickle_save dict: left, right [B,3,H,W], maxdisp, training (bool)
  OUT         written with torch.save: {'disp0': .., ['log_sigma0': ..]} (4 of each in training mode)
"""
import sys

import torch
import torch.nn.functional as F

EPS = 1e-5  # BatchNorm default


class Net:
    def __init__(self, sd, maxdisp, training):
        self.sd = {k[7:] if k.startswith("module.") else k: v for k, v in sd.items()}
        self.maxdisp = maxdisp
        self.training = training

    def w(self, name):
        return self.sd[name]

    def bn(self, p, x):
        # batch statistics in training mode, running statistics in eval mode (no update needed here)
        return F.batch_norm(x, self.w(p + ".running_mean").clone(), self.w(p + ".running_var").clone(),
                            self.w(p + ".weight"), self.w(p + ".bias"), self.training, 0.1, EPS)

    def convbn(self, p, x, stride, pad, dilation=1):
        padding = dilation if dilation > 1 else pad
        return self.bn(p + ".1", F.conv2d(x, self.w(p + ".0.weight"), None, stride, padding, dilation))

    def convbn3d(self, p, x, stride, pad):
        return self.bn(p + ".1", F.conv3d(x, self.w(p + ".0.weight"), None, stride, pad))

    def block(self, p, x, stride, dilation):
        out = F.relu(self.convbn(p + ".conv1.0", x, stride, 1, dilation))
        out = self.convbn(p + ".conv2", out, 1, 1, dilation)
        if p + ".downsample.0.weight" in self.sd:
            x = self.bn(p + ".downsample.1", F.conv2d(x, self.w(p + ".downsample.0.weight"), None, stride))
        return out + x  # no ReLU after the sum

    def layer(self, p, x, stride, dilation):
        i = 0
        while f"{p}.{i}.conv1.0.0.weight" in self.sd:
            x = self.block(f"{p}.{i}", x, stride if i == 0 else 1, dilation)
            i += 1
        return x

    def features(self, x):
        p = "feature_extraction"
        x = F.relu(self.convbn(p + ".firstconv.0", x, 2, 1))
        x = F.relu(self.convbn(p + ".firstconv.2", x, 1, 1))
        x = F.relu(self.convbn(p + ".firstconv.4", x, 1, 1))
        x = self.layer(p + ".layer1", x, 1, 1)
        l2 = self.layer(p + ".layer2", x, 2, 1)
        l3 = self.layer(p + ".layer3", l2, 1, 1)
        l4 = self.layer(p + ".layer4", l3, 1, 2)
        gwc = torch.cat((l2, l3, l4), 1)
        concat = None
        if p + ".lastconv.2.weight" in self.sd:
            concat = F.relu(self.convbn(p + ".lastconv.0", gwc, 1, 1))
            concat = F.conv2d(concat, self.w(p + ".lastconv.2.weight"))
        return gwc, concat

    @staticmethod
    def gwc_volume(a, b, D, groups):
        B, C, H, W = a.shape
        vol = a.new_zeros(B, groups, D, H, W)
        for d in range(min(D, W)):
            prod = a[:, :, :, d:] * b[:, :, :, :W - d]
            vol[:, :, d, :, d:] = prod.reshape(B, groups, C // groups, H, W - d).mean(2)
        return vol

    @staticmethod
    def concat_volume(a, b, D):
        B, C, H, W = a.shape
        vol = a.new_zeros(B, 2 * C, D, H, W)
        for d in range(min(D, W)):
            vol[:, :C, d, :, d:] = a[:, :, :, d:]
            vol[:, C:, d, :, d:] = b[:, :, :, :W - d]
        return vol

    def hourglass(self, p, x):
        c1 = F.relu(self.convbn3d(p + ".conv1.0", x, 2, 1))
        c2 = F.relu(self.convbn3d(p + ".conv2.0", c1, 1, 1))
        c3 = F.relu(self.convbn3d(p + ".conv3.0", c2, 2, 1))
        c4 = F.relu(self.convbn3d(p + ".conv4.0", c3, 1, 1))
        up5 = F.conv_transpose3d(c4, self.w(p + ".conv5.0.weight"), None, 2, 1, 1)
        c5 = F.relu(self.bn(p + ".conv5.1", up5) + self.convbn3d(p + ".redir2", c2, 1, 0))
        up6 = F.conv_transpose3d(c5, self.w(p + ".conv6.0.weight"), None, 2, 1, 1)
        return F.relu(self.bn(p + ".conv6.1", up6) + self.convbn3d(p + ".redir1", x, 1, 0))

    def head(self, p, x, H, W):
        x = F.relu(self.convbn3d(p + ".0", x, 1, 1))
        cost = F.conv3d(x, self.w(p + ".2.weight"), None, 1, 1)
        cost = F.interpolate(cost, size=(self.maxdisp, H, W), mode="trilinear", align_corners=False)[:, 0]
        prob = F.softmax(cost, dim=1)
        values = torch.arange(self.maxdisp, dtype=prob.dtype).view(1, -1, 1, 1)
        return (prob * values).sum(1)

    def forward(self, left, right):
        H, W = left.shape[2], left.shape[3]
        gl, cl = self.features(left)
        gr, cr = self.features(right)
        D = self.maxdisp // 4
        vol = self.gwc_volume(gl, gr, D, 40)
        if cl is not None:
            vol = torch.cat((vol, self.concat_volume(cl, cr, D)), 1)
        c0 = F.relu(self.convbn3d("dres0.0", vol, 1, 1))
        c0 = F.relu(self.convbn3d("dres0.2", c0, 1, 1))
        r = F.relu(self.convbn3d("dres1.0", c0, 1, 1))
        c0 = self.convbn3d("dres1.2", r, 1, 1) + c0
        o1 = self.hourglass("dres2", c0)
        o2 = self.hourglass("dres3", o1)
        o3 = self.hourglass("dres4", o2)
        disps = [self.head(f"classif{i}", v, H, W) for i, v in enumerate((c0, o1, o2, o3))]
        sigmas = []
        if "uncertdec.fc1.weight" in self.sd:
            pairs = [(i, j) for i in range(4) for j in range(i + 1, 4)]
            pdv = torch.stack([(disps[i] / self.maxdisp - disps[j] / self.maxdisp) ** 2 for i, j in pairs], -1)
            h = F.elu(F.linear(pdv, self.w("uncertdec.fc1.weight"), self.w("uncertdec.fc1.bias")))
            h = F.elu(F.linear(h, self.w("uncertdec.fc2.weight"), self.w("uncertdec.fc2.bias")))
            out = F.linear(h, self.w("uncertdec.fc3.weight"), self.w("uncertdec.fc3.bias"))
            sigmas = [out[..., k] for k in range(4)]
        if not self.training:
            disps, sigmas = disps[-1:], sigmas[-1:]
        return disps, sigmas


def main():
    args = sys.argv[1:]
    assert args and len(args) % 3 == 0, __doc__
    torch.set_num_threads(2)
    for checkpoint_path, case_path, out_path in zip(args[0::3], args[1::3], args[2::3]):
        checkpoint = torch.load(checkpoint_path, map_location="cpu")
        case = torch.load(case_path, map_location="cpu")
        net = Net(checkpoint["model"], int(case["maxdisp"]), bool(case["training"]))
        with torch.no_grad():
            disps, sigmas = net.forward(case["left"], case["right"])
        flat = {f"disp{i}": d.contiguous() for i, d in enumerate(disps)}
        flat.update({f"log_sigma{i}": s.contiguous() for i, s in enumerate(sigmas)})
        torch.save(flat, out_path)


if __name__ == "__main__":
    main()
