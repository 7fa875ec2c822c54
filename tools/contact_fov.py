"""Who could see whom at each healthy robot-robot contact of a saved campaign slice:

    python tools/contact_fov.py OUT METHOD

For every robot-robot contact that tools/contact_anatomy.py lists (healthy pairs), from the 10 Hz
truth of the run (a measurement, never fed to the robots): which robot was higher, whether each
robot had the other inside its LiDAR's field of view (the run's own mission.json sensors.lidar_fov_deg /
lidar_range_m, the defaults -7 .. 53 deg and 8 m where absent; in the level frame: the tilt, occlusion and dropouts ignored; tools/contact_visibility.py re-flies the runs for the body frame and the tracks) 0.5 s and 0.2 s
before it, whether the mover (contact_anatomy's) was blind to the other, and the pair's stack
phases when one of them was in LINK_LOST / FAILSAFE (its autopilot holding). Prints a markdown
table and the counts (docs/CONTROL.md "A neighbour in HOLD").
"""
from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOV_DEG = (-7.0, 53.0)
RANGE_M = 8.0
OUT, METH = sys.argv[1], sys.argv[2]
env = dict(os.environ, PYTHONPATH=str(ROOT))
lst = subprocess.run([sys.executable, str(ROOT / 'tools/contact_anatomy.py'), OUT, '--methods', METH, '--list'],
                     capture_output=True, text=True, env=env, check=True).stdout
rows = []
for ln in lst.splitlines():
    c = [x.strip() for x in ln.strip('|').split('|')]
    if len(c) == 12 and c[0].startswith('fault/') and c[3] == 'robot-robot':
        rows.append(c)
runs = {r['key']: r['out_dir'] for r in csv.DictReader(open(OUT + '/runs.csv'))}
def lidar_spec(run_dir):
    """The flown LiDAR's (from, to) elevation deg and range m: the run's mission.json sensors."""
    s = json.loads((Path(run_dir) / 'mission.json').read_text()).get('sensors') or {}
    return tuple(s.get('lidar_fov_deg', FOV_DEG)), float(s.get('lidar_range_m', RANGE_M))
def sees(a, b, fov, rng):
    dx, dy, dz = (float(b[k]) - float(a[k]) for k in ('x_m', 'y_m', 'z_m'))
    h = math.hypot(dx, dy); el = math.degrees(math.atan2(dz, h))
    return h <= rng and fov[0] <= el <= fov[1]
cache = {}
specs = set()
print('| flight | t s | pair | phase | roles | horiz m | vert m | closing m/s | mover | upper | sees -0.5 s (i>j, j>i) | sees -0.2 s | mover blind to the other | HOLD (stack phase) |')
print('|---|---|---|---|---|---|---|---|---|---|---|---|---|---|')
C = Counter()
for c in rows:
    key, t0, pair = c[0], float(c[1]), c[2]
    i, j = map(int, pair.split('-'))
    d = runs[key]
    if d not in cache:
        ts = defaultdict(dict)
        with open(d + '/timeseries.csv') as f:
            for r in csv.DictReader(f):
                ts[round(float(r['t_s']), 1)][r['entity']] = r
        cache = {d: ts}
    ts = cache[d]
    fov, rng = lidar_spec(d)
    specs.add((fov, rng))
    vis = []
    for dt in (0.5, 0.2):
        t = round(round((t0 - dt) * 10) / 10, 1)
        a, b = ts[t][f'robot{i}'], ts[t][f'robot{j}']
        vis.append(('S' if sees(a, b, fov, rng) else '-') + ('S' if sees(b, a, fov, rng) else '-'))
        if dt == 0.2:
            upper = i if float(a['z_m']) > float(b['z_m']) else j
            modes = f"{a['mode']}/{b['mode']}"
            hor = math.hypot(float(a['x_m']) - float(b['x_m']), float(a['y_m']) - float(b['y_m']))
    mover = c[11]
    mv = {'i': i, 'j': j}.get(mover)
    blind = '-'
    if mv is not None:
        other_sees = vis[1][0] if mv == i else vis[1][1]
        blind = 'yes' if other_sees == '-' else 'no'
        C['mover ' + ('upper' if mv == upper else 'lower') + (' blind' if blind == 'yes' else ' seeing')] += 1
    C['one-sided' if vis[1] in ('S-', '-S') else ('both see' if vis[1] == 'SS' else 'neither')] += 1
    hold = 'link_lost' in modes or 'failsafe' in modes
    C['hold'] += hold
    print(f'| {key.rsplit("/",1)[1]} | {t0:.2f} | {pair} | {c[4]} | {c[5]} | {c[6]} | {c[7]} | {c[8]} | {mover} | {upper} | {vis[0]} | {vis[1]} | {blind} | {modes if hold else "-"} |')
print()
print('LiDAR (elevation deg, range m):', '; '.join(f'{f[0]:g} .. {f[1]:g} deg, {r:g} m' for f, r in sorted(specs)) or '-')
print(len(rows), 'robot-robot contacts;', ', '.join(f'{k}: {v}' for k, v in sorted(C.items())))
