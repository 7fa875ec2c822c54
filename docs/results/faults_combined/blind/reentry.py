"""Per seed: the link-lost robot's re-entry (events) and motion over 3 s after its link returns
(truth 10 Hz): peak |vz|, peak horizontal speed; healthy contacts involving it after the loss / all."""
import csv, json, math, sys
from collections import defaultdict
def one(run):
    s = json.load(open(f"{run}/summary.json")); ev = s['events']
    lost = [e for e in ev if e['type'] == 'link_loss']
    if not lost: return None
    r, t0 = lost[0]['robot'], lost[0]['t_s']
    back = next((e['t_s'] for e in ev if e['type'] == 'link_restored' and e['robot'] == r), None)
    reent = next((e['t_s'] for e in ev if e.get('robot') == r and e['type'] == 'stack' and 're-entered OFFBOARD' in e['text'] and e['t_s'] > t0), None)
    failed = set(s.get('motor_failed_robots') or [])
    cont = [e for e in ev if e['type'] == 'collision' and e.get('contact') == 'robot-robot' and e['robot'] not in failed and e.get('other') not in failed]
    mine = [e for e in cont if r in (e['robot'], e.get('other')) and e['t_s'] > t0]
    vz = vh = 0.0
    for row in csv.DictReader(open(f"{run}/timeseries.csv")):
        if row['entity'] != f'robot{r}': continue
        t = float(row['t_s'])
        if back is not None and back <= t <= back + 3.0:
            vz = max(vz, abs(float(row['vz_m_s']))); vh = max(vh, math.hypot(float(row['vx_m_s']), float(row['vy_m_s'])))
    return r, t0, back, reent, vz, vh, len(mine), len(cont), s['success']
for seed in map(int, sys.argv[3:]):
    out = []
    for tag, d in (('A', sys.argv[1]), ('B', sys.argv[2])):
        x = one(f"{d}/fault__combined__dissipative__{seed}")
        out.append(f"{tag}: re-entry {x[3]} vz {x[4]:.2f} vh {x[5]:.2f} contacts with it {x[6]}/{x[7]} {'S' if x[8] else 'F'}" if x else f"{tag}: -")
    x = one(f"{sys.argv[1]}/fault__combined__dissipative__{seed}")
    print(f"seed {seed} robot {x[0]} lost {x[1]:.2f} back {x[2]}  " + " | ".join(out))
