"""Variants of the synthetic validation sequence (05) and of the real sample scans that move one
property toward the other domain, for the sim-to-real sensitivity probe (issue 15 item 4).
Each variant is a KITTI-layout root: <variant>/sequences/SS/{velodyne,labels}."""
import numpy as np, os, glob, shutil, math
HERE = os.path.dirname(os.path.abspath(__file__))
SYN = '/work/mainjob/data/synth/kitti64-6x40-s0/sequences/05'
REAL = '/work/shared/data/semantickitti-sample/sequences/00'

def rot_y(p, deg):  # pitch: rotate about the y axis
    t = math.radians(deg); c, s = math.cos(t), math.sin(t)
    x, z = p[:, 0].copy(), p[:, 2].copy()
    p[:, 0] = c * x + s * z; p[:, 2] = -s * x + c * z
def rot_x(p, deg):  # roll: rotate about the x axis
    t = math.radians(deg); c, s = math.cos(t), math.sin(t)
    y, z = p[:, 1].copy(), p[:, 2].copy()
    p[:, 1] = c * y - s * z; p[:, 2] = s * y + c * z

def variant(src, seq, name, f):
    out = f'{HERE}/{name}/sequences/{seq}'
    os.makedirs(f'{out}/velodyne', exist_ok=True); os.makedirs(f'{out}/labels', exist_ok=True)
    for b in sorted(glob.glob(f'{src}/velodyne/*.bin')):
        p = np.fromfile(b, dtype=np.float32).reshape(-1, 4).copy()
        lab = b.replace('/velodyne/', '/labels/').replace('.bin', '.label')
        l = np.fromfile(lab, dtype=np.uint32)
        p, l = f(p, l)
        p.astype(np.float32).tofile(f'{out}/velodyne/{os.path.basename(b)}')
        l.astype(np.uint32).tofile(f'{out}/labels/{os.path.basename(lab)}')

def pitch(d):
    def f(p, l): rot_y(p, d); return p, l
    return f
def roll(d):
    def f(p, l): rot_x(p, d); return p, l
    return f
def zshift(dz):
    def f(p, l): p[:, 2] += dz; return p, l
    return f
def const_int(v):
    def f(p, l): p[:, 3] = v; return p, l
    return f
def real_intensity():
    """Resample intensities from the real scans' per-class intensity distribution (by learning
    class via the raw id's lower 16 bits), so the synthetic intensity model is replaced."""
    rp = []; rl = []
    for b in sorted(glob.glob(f'{REAL}/velodyne/*.bin')):
        rp.append(np.fromfile(b, dtype=np.float32).reshape(-1, 4)[:, 3])
        rl.append(np.fromfile(b.replace('/velodyne/', '/labels/').replace('.bin', '.label'), dtype=np.uint32) & 0xFFFF)
    rp = np.concatenate(rp); rl = np.concatenate(rl)
    rng = np.random.default_rng(0)
    def f(p, l):
        sem = l & 0xFFFF
        for c in np.unique(sem):
            m = sem == c; pool = rp[rl == c]
            if len(pool) == 0: pool = rp
            p[m, 3] = rng.choice(pool, m.sum())
        return p, l
    return f

if __name__ == '__main__':
    for name, f in [('syn_pitch2', pitch(2)), ('syn_pitch4', pitch(4)), ('syn_roll3', roll(3)),
                    ('syn_zdown0p3', zshift(-0.3)), ('syn_zup0p3', zshift(0.3)),
                    ('syn_int0p3', const_int(0.3)), ('syn_int_real', real_intensity())]:
        variant(SYN, '05', name, f)
    for name, f in [('real_int0p3', const_int(0.3)), ('real_pitch-2', pitch(-2)), ('real_pitch2', pitch(2))]:
        variant(REAL, '00', name, f)
    print('ok')
