"""Table of the sim-to-real probe: mIoU (present classes and SK-API) per variant, mean ± std over
the checkpoints given by a tag prefix; per-class IoU on the real scans."""
import json, glob, sys, statistics as st, collections
d = sys.argv[1]; prefix = sys.argv[2] if len(sys.argv) > 2 else ''
by = collections.defaultdict(list)
for f in sorted(glob.glob(f'{d}/{prefix}*.json')):
    tag, var = f.split('/')[-1][:-5].rsplit('.', 1)
    j = json.load(open(f))['points']
    by[var].append((tag, j))
def ms(v):
    return f"{100*st.mean(v):.1f} ± {100*st.stdev(v):.1f}" if len(v) > 1 else f"{100*v[0]:.1f}"
order = ['syn'] + sorted(k for k in by if k.startswith('syn_')) + ['real'] + sorted(k for k in by if k.startswith('real_'))
base = {k: [x[1]['miou_present'] for x in by[k]] for k in by}
print('| data | n | mIoU (present) | mIoU (SK-API, 19) | Δ vs clean (pp, paired) |\n|---|---|---|---|---|')
for k in order:
    if k not in by: continue
    p = [x[1]['miou_present'] for x in by[k]]; a = [x[1]['miou_sk_api'] for x in by[k]]
    ref = 'syn' if k.startswith('syn') else 'real'
    dl = [x - y for x, y in zip(p, base[ref])] if k != ref else None
    print(f"| {k} | {len(p)} | {ms(p)} | {ms(a)} | {ms(dl) if dl else ''} |")
print()
if 'real' in by:
    names = [c['name'] for c in by['real'][0][1]['classes']]
    print('| class | gt pts (real) | IoU real | IoU syn | pred pts real |\n|---|---|---|---|---|')
    for i, n in enumerate(names):
        r = [x[1]['classes'][i] for x in by['real']]; s = [x[1]['classes'][i] for x in by['syn']]
        if r[0]['gt_points'] == 0 and all(c['pred_points'] == 0 for c in r): continue
        iou = lambda cs: ms([c['iou'] for c in cs]) if all(c['iou'] is not None for c in cs) else '-'
        print(f"| {n} | {r[0]['gt_points']} | {iou(r)} | {iou(s)} | {int(st.mean(c['pred_points'] for c in r))} |")
