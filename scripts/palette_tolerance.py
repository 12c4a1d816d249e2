#!/usr/bin/env python3
# docs/reliability.md "Labels and photos as tools write them": the measurements behind
# run_bev's default --palette-tolerance. Usage: /work/venv/bin/python scripts/palette_tolerance.py
# Share of pixels of JPEG-compressed / resampled class images that land exactly on, within T of
# (right class / wrong class), or beyond T from the palette; the PNG class is the truth.
import io, sys, glob, numpy as np
from PIL import Image
def palette(path):
    cols, cls = [], []
    for l in open(path):
        l = l.strip()
        if not l or l.startswith('#'): continue
        f = [x.strip() for x in l.split(',')]
        cls.append(int(f[0])); cols.append([int(f[2]), int(f[3]), int(f[4])])
    return np.array(cols, np.int32), np.array(cls)
def classify(img, cols, cls, tol):
    px = img.reshape(-1, 3).astype(np.int32)
    d = ((px[:, None, :] - cols[None, :, :]) ** 2).sum(-1)
    j = d.argmin(1); dm = d[np.arange(len(px)), j]
    c = cls[j].copy(); c[dm > tol * tol] = 255
    return c, dm
root = __import__('os').path.dirname(__import__('os').path.dirname(__import__('os').path.abspath(__file__)))
sets = [('camera', f'{root}/examples/data/front/*.png', 'cam2bev_input_10.csv'),
        ('label', f'{root}/examples/data/bev+occlusion/*.png', 'cam2bev_bev_9_occl.csv')]
tols = [0, 8, 16, 24, 32, 48, 64]
for name, pat, pal in sets:
    cols, cls = palette(f'{root}/palettes/{pal}')
    files = sorted(glob.glob(pat))
    for kind in ['jpeg75', 'jpeg90', 'jpeg95', 'bilinear0.5']:
        acc = {t: [0, 0, 0, 0] for t in tols}
        n = 0
        for f in files:
            im = Image.open(f).convert('RGB')
            truth_img = np.asarray(im)
            if kind.startswith('jpeg'):
                b = io.BytesIO(); im.save(b, 'JPEG', quality=int(kind[4:])); b.seek(0)
                noisy = np.asarray(Image.open(b).convert('RGB'))
                truth, _ = classify(truth_img, cols, cls, 0)
            else:
                w, h = im.size
                noisy = np.asarray(im.resize((w // 2, h // 2), Image.BILINEAR))
                truth, _ = classify(np.asarray(im.resize((w // 2, h // 2), Image.NEAREST)), cols, cls, 0)
            # subsample pixels for speed
            idx = np.arange(0, noisy.shape[0] * noisy.shape[1], 7)
            nz = noisy.reshape(-1, 3)[idx]; tr = truth[idx]
            ok = tr != 255
            for t in tols:
                c, dm = classify(nz, cols, cls, t)
                exact = (dm == 0)
                right = (c == tr) & ~exact & ok
                wrong = (c != tr) & (c != 255) & ok
                unk = (c == 255) & ok
                a = acc[t]; a[0] += (exact & ok).sum(); a[1] += right.sum(); a[2] += wrong.sum(); a[3] += unk.sum()
            n += ok.sum()
        print(name, kind, n)
        for t in tols:
            a = acc[t]
            print(f'  T={t:3d} exact {100*a[0]/n:6.2f}%  snapped right {100*a[1]/n:6.2f}%  snapped wrong {100*a[2]/n:5.2f}%  unknown {100*a[3]/n:6.2f}%  class agreement {100*(a[0]+a[1])/n:6.2f}%')
