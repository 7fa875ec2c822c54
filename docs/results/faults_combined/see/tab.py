"""Slice table, one line per runs.csv, paired by seed against the first (the base):
strict (Wilson 95 %), delivered, payload dropped, flights with a robot down, healthy contacts per
flight median (max) and total, LiDAR neighbours seen per robot (median of flights), first failed
criterion (contact / delivered / dropped), strict gained / lost (seeds), contacts fewer / more.

    python tab.py METHOD LO HI BASE.csv VAR.csv [VAR2.csv ...]     (seeds LO <= repeat < HI)
"""
import csv, math, re, statistics, sys
from collections import Counter


def contacts(r):
    m = re.search(r'(\d+) collisions', r['failed_criteria'] or '')
    return int(m.group(1)) if m else 0


def load(p, meth, lo, hi):
    return {int(r['repeat']): r for r in csv.DictReader(open(p))
            if r['method'] == meth and lo <= int(r['repeat']) < hi}


def wilson(k, n, z=1.959964):
    if n == 0:
        return (0.0, 0.0)
    p = k / n; d = 1 + z * z / n; c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (100 * max(0.0, c - h), 100 * min(1.0, c + h))


meth, lo, hi, base = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
B = load(base, meth, lo, hi)
print('| runs | flights | strict (Wilson 95 %) | delivered | dropped | a robot down | healthy contacts / flight, median (max) | total '
      '| neighbours seen / robot | first failure: contact / delivered / dropped | strict gained / lost (seeds) | contacts fewer / more |')
print('|---|---|---|---|---|---|---|---|---|---|---|---|')
for p in [base] + sys.argv[5:]:
    V = load(p, meth, lo, hi)
    ks = sorted(set(V) & set(B))
    n = len(ks)
    s = sum(V[k]['success'] == 'True' for k in ks)
    dl = sum(V[k]['delivered'] == 'True' for k in ks)
    dr = sum('payload dropped' in (V[k]['failed_criteria'] or '') for k in ks)
    down = sum(int(float(V[k]['robots_down'] or 0)) > 0 for k in ks)
    c = [contacts(V[k]) for k in ks]
    nb = statistics.median(float(V[k]['neighbours_seen_mean']) for k in ks) if ks else 0.0
    ff = Counter(V[k]['first_failure'] for k in ks)
    lw, hw = wilson(s, n)
    name = '/'.join(p.split('/')[-2:])
    line = (f"| {name} | {n} | {s}/{n} ({lw:.1f}-{hw:.1f} %) | {dl} | {dr} | {down} | {statistics.median(c) if c else 0:.1f} ({max(c) if c else 0}) "
            f"| {sum(c)} | {nb:.2f} | {ff['contact']} / {ff['delivered']} / {ff['dropped']}")
    if p != base:
        gain = [k for k in ks if V[k]['success'] == 'True' and B[k]['success'] != 'True']
        lost = [k for k in ks if V[k]['success'] != 'True' and B[k]['success'] == 'True']
        fewer = sum(contacts(V[k]) < contacts(B[k]) for k in ks)
        more = sum(contacts(V[k]) > contacts(B[k]) for k in ks)
        line += f" | {', '.join(map(str, gain)) or '-'} / {', '.join(map(str, lost)) or '-'} | {fewer} / {more} |"
    else:
        line += ' | | |'
    print(line)
