"""Tab. 5 from rescore.csv: each grid on full scans and at 20k points, paired against 32 x 256."""
import os
HERE = os.path.dirname(os.path.abspath(__file__))
import csv, statistics as st, re
rows=[r for r in csv.DictReader(open(os.path.join(HERE, 'rescore.csv'))) if r['grid']=='ablation_resolution_out']
occ={}
for l in open(os.path.join(HERE, 'occupancy.txt')):
    m=re.match(r'(\d+)x(\d+): occupied full ([\d.]+)% 20k ([\d.]+)%',l)
    if m: occ[(int(m[1]),int(m[2]))]=(m[3],m[4])
paper={(32,1024):(64,2048,66.8),(32,512):(64,1024,67.1),(16,1024):(32,2048,65.5),(32,256):(64,512,67.6),(16,512):(32,1024,66.0),(32,128):(64,256,64.3),(16,256):(32,512,65.5),(16,128):(32,256,64.3)}
def g(h,w,col): return {r['seed']:float(r[col]) for r in rows if r['cell']==f'height={h},width={w}'}
def ms(v): v=list(v.values()); return f"{st.mean(v):.1f} ± {st.stdev(v):.1f}" if len(v)>1 else "—"
def pd(a,b):
    s=sorted(set(a)&set(b)); d=[a[k]-b[k] for k in s]
    if len(d)<2: return ""
    m=st.mean(d); sd=st.stdev(d); ag=sum((x>0)==(m>0) for x in d)
    return f"{m:+.1f} ± {sd:.1f}{' *' if abs(m)>sd else ''} ({ag}/{len(d)})"
print("| H × W (paper's) | frustums | occupied at 20k / full | mIoU, full scans | Δ vs 32 × 256 | mIoU at 20k | Δ vs 32 × 256 | paper mIoU (Δ vs 64 × 512) |")
print("|---|---|---|---|---|---|---|---|")
for (h,w),(ph,pw,pm) in paper.items():
    f,b=g(h,w,'full'),g(h,w,'sub0'); rf,rb=g(32,256,'full'),g(32,256,'sub0')
    ref=(h,w)==(32,256)
    o=occ.get((h,w),('?','?'))
    print(f"| {h} × {w} ({ph} × {pw}) | {h*w:,} | {o[1]} % / {o[0]} % | {ms(f)} | {'reference' if ref else pd(f,rf)} | {ms(b)} | {'reference' if ref else pd(b,rb)} | {pm} ({pm-67.6:+.1f}) |")
