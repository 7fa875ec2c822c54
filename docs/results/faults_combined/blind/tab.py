"""Slice table: strict (Wilson 95 %), delivered, robots down (flights), healthy contacts median (max) / total,
paired vs a base: strict gained/lost seeds, contacts fewer/more.  usage: tab.py METHOD LO HI BASE.csv VAR.csv [VAR2.csv ...]"""
import csv, math, re, statistics, sys
def hc(r):
    m = re.search(r'(\d+) collisions', r['failed_criteria'] or ''); return int(m.group(1)) if m else 0
def load(p, meth, lo, hi):
    out = {}
    for r in csv.DictReader(open(p)):
        if r['method'] == meth and lo <= int(r['repeat']) < hi:
            out[int(r['repeat'])] = r
    return out
def wilson(k, n, z=1.959964):
    if n == 0: return (0, 0)
    p = k / n; d = 1 + z*z/n; c = (p + z*z/(2*n)) / d; h = z*math.sqrt(p*(1-p)/n + z*z/(4*n*n)) / d
    return (100*max(0, c-h), 100*min(1, c+h))
meth, lo, hi, base = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
B = load(base, meth, lo, hi)
for p in [base] + sys.argv[5:]:
    V = load(p, meth, lo, hi)
    ks = sorted(set(V) & set(B)) if p != base else sorted(B)
    n = len(ks); s = sum(V[k]['success'] == 'True' for k in ks); dl = sum(V[k]['delivered'] == 'True' for k in ks)
    down = sum(int(float(V[k]['robots_down'] or 0)) > 0 for k in ks)
    c = [hc(V[k]) for k in ks]
    lo_w, hi_w = wilson(s, n)
    line = f"{p.split('/')[-2] if '/' in p else p} | {n} | {s}/{n} ({lo_w:.1f}-{hi_w:.1f} %) | {dl} | {down} | {statistics.median(c) if c else 0:.1f} ({max(c) if c else 0}) | {sum(c)}"
    if p != base:
        gain = [k for k in ks if V[k]['success'] == 'True' and B[k]['success'] != 'True']
        lost = [k for k in ks if V[k]['success'] != 'True' and B[k]['success'] == 'True']
        fewer = sum(hc(V[k]) < hc(B[k]) for k in ks); more = sum(hc(V[k]) > hc(B[k]) for k in ks)
        line += f" | {fewer} / {more} | gained {gain} lost {lost}"
    print(line)
