#!/usr/bin/python3
"""Independent numpy re-statement of the tables of SEDNet's offline report
(post_process/generate_statistic.py -> statistic.txt) and of the calibration readings, compared
with sedloss-eval's --json and --report outputs.

usage: reference_report.py PRED.npy GT.npy UNC.npy KIND OURS.json OURS.txt RULE K [TOLERANCE]
  KIND: sigma | log_sigma | confidence;  RULE: soft | fixed | none
Every value of the JSON's "offline_report" (and "calibration") must agree within TOLERANCE
(relative, default 1e-6), and OURS.txt must equal the statistic.txt rendered here from these
values, with Python's own number printing. Exit 0 on agreement, 1 otherwise, 77 without numpy.

Conventions shared with the library (tools/README.md): valid = 0 < gt < 192; a D1 outlier has
eps > 3 and eps > 0.05 |gt|; cut i of 20 keeps floor(i n / 20) pixels; pixels tied in the key
across a cut contribute their group's mean (the tie rule); the keypoint of a cut is the value at
position cut - 1 of the ascending order (index -1, the largest, for an empty cut).
"""
import json
import math
import sys

try:
    import numpy as np
except ImportError:
    sys.exit(77)

pred_path, gt_path, unc_path, kind, ours_json, ours_txt, rule, k = sys.argv[1:9]
k = float(k)
tol = float(sys.argv[9]) if len(sys.argv) > 9 else 1e-6

pred, gt, unc = np.load(pred_path), np.load(gt_path), np.load(unc_path)
mask = (gt > 0) & (gt < 192)
# float32 arithmetic for eps and the signed error, as the reference (torch float32)
signed = (gt[mask] - pred[mask]).astype(np.float64)
e32 = np.abs(pred[mask] - gt[mask])
e = e32.astype(np.float64)
g = gt[mask].astype(np.float64)
u = unc[mask]
if kind == 'log_sigma':
    u = np.exp(u.astype(np.float32))
u = u.astype(np.float64)
has_sigma = kind != 'confidence'
key = u if has_sigma else -u
n = e.size
outlier = ((e > 3) & (e > 0.05 * np.abs(g))).astype(np.float64)


def mean_std(v):
    v = np.asarray(v, dtype=np.float64)
    return (float('nan'), float('nan')) if v.size == 0 else (float(np.mean(v)), float(np.std(v)))


def tie_curve(kk, vv):
    """Density curve, 21 points, with the tie rule at every cut."""
    order = np.argsort(kk, kind='stable')
    ks, vs = kk[order], vv[order]
    cs = np.concatenate([[0.0], np.cumsum(vs)])
    out = [0.0]
    for i in range(1, 21):
        c = i * kk.size // 20
        if c == 0:
            out.append(0.0)
            continue
        t = ks[c - 1]
        lo, hi = np.searchsorted(ks, t, 'left'), np.searchsorted(ks, t, 'right')
        out.append((cs[lo] + (c - lo) * (cs[hi] - cs[lo]) / (hi - lo)) / c)
    return out


def auc(curve):
    return float(np.trapz(curve, dx=1 / 20) * 100)


def keypoints(v):
    s = np.sort(v)
    return [0.0] + [float(s[i * v.size // 20 - 1]) for i in range(1, 21)]


def pearson(x, y):
    x, y = x - x.mean(), y - y.mean()
    return float(np.sum(x * y) / np.sqrt(np.sum(x * x) * np.sum(y * y)))


def weighted_median(values, weights, c):
    o = np.argsort(values, kind='stable')
    v, cw = values[o], np.cumsum(weights[o])

    def q(pos):
        i = int(np.searchsorted(cw, pos, side='right'))
        return v[min(i, v.size - 1)]
    return 0.5 * (q(0.5 * (c - 1)) + q(0.5 * c))


ref = {}
mu, sd = float(np.mean(e)), float(np.std(e))
if rule == 'soft':
    inl = np.abs(e - mu) < k * sd
elif rule == 'fixed':
    inl = e < k
else:
    inl = np.ones(n, dtype=bool)
ref['inlier_fraction'] = float(np.mean(inl))
ref['global.signed_error'] = mean_std(signed)
ref['global.error'] = mean_std(e)
ref['global.d1'] = float(np.mean(outlier))
ref['global.error_inliers'] = mean_std(e[inl])
ref['global.d1_inliers'] = float(np.mean(outlier[inl]))
b = ref['global.d1']
ref['auc.gt_error.auc_epe'] = auc(tie_curve(e, e))
ref['auc.gt_error.auc_d1'] = (b + (1 - b) * math.log(1 - b)) * 100
ref['auc.gt_error.coef'] = 1.0
ref['auc.uncertainty.auc_epe'] = auc(tie_curve(key, e))
ref['auc.uncertainty.auc_d1'] = auc(tie_curve(key, outlier))
ref['auc.uncertainty.coef'] = pearson(key, e)
ref['keypoints.error'] = keypoints(e)
ref['keypoints.uncertainty'] = keypoints(key)
ref['keypoints.error_inliers'] = keypoints(e[inl])
ref['keypoints.uncertainty_inliers'] = keypoints(key[inl])
ref['global.uncertainty'] = mean_std(u)
if has_sigma:
    m = np.abs(e - u)
    ref['global.ape'] = mean_std(m)
    c = int(0.95 * n)
    t = np.sort(e)[c - 1]
    less, equal = np.sum(e < t), np.sum(e == t)
    w = np.where(e < t, 1.0, np.where(e == t, (c - less) / equal, 0.0))
    ref['global.ape_median'] = weighted_median(m[w > 0], w[w > 0], c)
    mults = [1, 2, 3, 4, 8, 16, 32, 64]
    within = [e <= q * u for q in mults]
    ref['s_vs_prediction.fraction'] = [float(np.mean(x)) for x in within]
    ref['s_vs_prediction.epe'] = [float(np.mean(e[x])) if x.any() else float('nan') for x in within]
    precision = []
    for tt in [1, 3, 5, 7, 9]:
        sel = np.abs(e - mu) < tt * sd
        precision.append((float(np.mean(sel)), mean_std(e[sel]), mean_std(u[sel])))
    ref['precision'] = precision
    levels = [0.05 * j for j in range(1, 20)]
    cov = [float(np.mean(e <= -math.log1p(-p) * u)) for p in levels]
    ref['calibration.coverage'] = cov
    ref['calibration.calibration_error'] = float(np.mean(np.abs(np.array(cov) - np.array(levels))))
    ref['calibration.nll'] = float(np.mean(e / u + np.log(2 * u)))
    ref['calibration.normalised_auc'] = ref['auc.uncertainty.auc_epe'] / mu

ours_all = json.load(open(ours_json))
ours = ours_all['offline_report']


def flat(x):
    if isinstance(x, dict):
        return [x['mean'], x['std']]
    if isinstance(x, (list, tuple)):
        out = []
        for y in x:
            out += flat(y)
        return out
    return [x]


def lookup(path):
    node = ours_all if path.startswith('calibration.') else ours
    for part in path.split('.'):
        node = node[part]
    return node


worst = 0.0
failed = []
for path, value in ref.items():
    if path == 'precision':
        theirs = [[p['fraction'], p['error'], p['sigma']] for p in ours['precision']]
    else:
        theirs = lookup(path)
    a, bb = flat(value), flat(theirs)
    if len(a) != len(bb):
        failed.append(f'{path}: {len(a)} values here, {len(bb)} in the JSON')
        continue
    for x, y in zip(a, bb):
        x = float(x)
        y = float('nan') if y is None else float(y)
        if math.isnan(x) and math.isnan(y):
            continue
        rel = abs(x - y) / max(abs(x), 1e-12)
        worst = max(worst, rel)
        if not rel <= tol:
            failed.append(f'{path}: reference {x!r} sedloss {y!r} relative {rel:.2e}')
print(f'{len(ref)} entries, worst relative difference {worst:.2e}')

# ------------------------------------------------------------------ the text, rendered here
# From the JSON's values (checked above), with Python's and numpy's own number printing: the
# text must then match character for character.


def mine(path):
    v = lookup(path)
    if isinstance(v, dict):
        return (v['mean'], v['std'])
    return v


ref = {path: (mine(path) if path != 'precision' else
              [(p['fraction'], (p['error']['mean'], p['error']['std']),
                (p['sigma']['mean'], p['sigma']['std'])) for p in ours['precision']])
       for path in ref}
mu, sd = ref['global.error']


def table(title, header, rows):
    rows = [[str(c) for c in r] for r in rows]
    width = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]

    def centre(text, w):  # PrettyTable's rule: odd slack right for odd text, left for even
        slack = w - len(text)
        left = right = slack // 2
        if slack % 2:
            if len(text) % 2:
                right += 1
            else:
                left += 1
        return ' ' * left + text + ' ' * right
    rule_line = '+' + '+'.join('-' * (w + 2) for w in width) + '+'
    inner = len(rule_line) - 2
    out = ['+' + '-' * inner + '+', '|' + centre(title, inner) + '|', rule_line,
           '|' + '|'.join(' ' + centre(h, w) + ' ' for h, w in zip(header, width)) + '|',
           rule_line]
    out += ['|' + '|'.join(' ' + centre(c, w) + ' ' for c, w in zip(r, width)) + '|' for r in rows]
    out.append(rule_line)
    return '\n'.join(out) + '\n'


f32 = np.float32


def r32(x):
    return np.round(f32(x), 4)


def pct(fr):
    return np.round(fr, 4) * 100


txt = ''
if has_sigma and rule != 'none':
    kk = ('%g' % k)
    txt += ('inliers def: epe< mu+ {}sigma\n'.format(kk) if rule == 'soft'
            else 'inliers def: epe< {}\n'.format(kk))
    txt += 'inliers pct: {:.4f}\n'.format(ref['inlier_fraction'])
d1_row = ['D1', np.round(ref['global.d1'], 6), '-']
if has_sigma:
    rows = [['EPE', *map(r32, ref['global.error'])], ['S', *map(r32, ref['global.uncertainty'])],
            d1_row, ['|EPE-S|', *map(r32, ref['global.ape'])],
            ['|EPE-S|(mid)', r32(ref['global.ape_median']), '-']]
else:
    rows = [['signed_error', *map(r32, ref['global.signed_error'])],
            ['abs_error', *map(r32, ref['global.error'])],
            ['conf_est', *map(r32, ref['global.uncertainty'])], d1_row]
txt += table('Global statistic', ['name', 'mean', 'std'], rows)
txt += table('AUC statistic', ['sort by', 'AUC(EPE)', 'AUC(D1)', 'coef'],
             [['gt_error', ref['auc.gt_error.auc_epe'], ref['auc.gt_error.auc_d1'], r32(1.0)],
              ['s' if has_sigma else 'conf', ref['auc.uncertainty.auc_epe'],
               ref['auc.uncertainty.auc_d1'], r32(ref['auc.uncertainty.coef'])]])


def column(v):
    return [0] + [f32(x) for x in v[1:]]


cols = [list(np.linspace(0, 100, 21)), column(ref['keypoints.error']),
        column(ref['keypoints.uncertainty'])]
header = ['%', 'EPE', 'S' if has_sigma else 'Conf']
if has_sigma:
    cols += [column(ref['keypoints.error_inliers']), column(ref['keypoints.uncertainty_inliers'])]
    header += ['EPE(inliers)', 'S(inliers)']
txt += table('keypoints statistic', header, [list(r) for r in zip(*cols)])
if has_sigma:
    rows = [['all', pct(1.0), r32(mu)]]
    for q, fr, ep in zip(mults, ref['s_vs_prediction.fraction'], ref['s_vs_prediction.epe']):
        rows.append(['<= {}s'.format(q), pct(fr), r32(ep)])
    txt += table('S vs. Prediction', ['Thres', '% of px', 'EPE'], rows)
    su = ref['global.uncertainty']
    rows = [['all', pct(1.0), r32(mu), r32(sd), r32(su[0]), r32(su[1])]]
    for tt, (fr, es, ss) in zip([1, 3, 5, 7, 9], ref['precision']):
        rows.append([' |epe - epe_miu| < {} epe_std'.format(tt), pct(fr), r32(es[0]), r32(es[1]),
                     r32(ss[0]), r32(ss[1])])
    txt += table('Precision statistic',
                 ['Thres', '% of px', 'abs_error_avg', 'abs_error_std', 's_avg', 's_std'], rows)

ours_text = open(ours_txt).read()
if ours_text != txt:
    import difflib
    failed.append('statistic.txt differs:\n' + ''.join(
        difflib.unified_diff(txt.splitlines(True), ours_text.splitlines(True), 'numpy',
                             'sedloss')))
for f in failed:
    print(f)
sys.exit(1 if failed else 0)
