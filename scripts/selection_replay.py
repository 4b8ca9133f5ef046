#!/usr/bin/env python3
"""Replays selection rules offline over the candidates of one `rewam plan` run.

    scripts/selection_replay.py DETAILS.jsonl ORACLE_DIR [BASE_RULE]

DETAILS: the run's details file (every candidate's per-world sub-scores); ORACLE_DIR: scripts/oracle_modes.py's
output for the same run (each candidate's PDMS in the logged world, one report per mode). For every rule (a score
per candidate computed from the details alone, the highest wins, ties to the higher expected PDMS, then the lower
mode, as the planner does) prints the logged-world PDMS of its choices per group and the paired difference to
BASE_RULE (default 'worst') with a 95% bootstrap interval. Checks that the 'worst' rule reproduces the planner's own
choices (when the run used it). Use on a validation split: rules chosen here are tuned on it.
"""
import csv, json, sys, random, math
details, oracle_dir = sys.argv[1], sys.argv[2]
rows = [json.loads(l) for l in open(details)]
M = len(rows[0]['candidates'])
logged = {}
for m in range(M):
    for r in csv.DictReader(open(f"{oracle_dir}/mode{m}.report/scenes.csv")):
        logged.setdefault(r['scene_id'], {})[m] = float(r['pdms'])
        logged[r['scene_id']]['group'] = r['interaction_group']

def dist(a, b):
    return sum(math.hypot(p[0]-q[0], p[1]-q[1]) for p, q in zip(a, b)) / len(a)

def sub(c, key_nc, key_ttc, wep=5.0):
    return c[key_nc] * c['dac'] * (5 * c[key_ttc] + wep * c['ep'] + 2 * c['comfort']) / (7 + wep)

def rule_factory():
    R = {}
    R['worst'] = lambda d: [sub(c, 'worst_nc', 'worst_ttc') for c in d['scores']]
    R['worst_nc'] = lambda d: [sub(c, 'worst_nc', 'mean_ttc') for c in d['scores']]
    R['expected'] = lambda d: [c['expected_pdms'] for c in d['scores']]
    def meannc(d):
        out = []
        for c in d['scores']:
            nc = sum(w['nc'] for w in c['worlds']) / len(c['worlds'])
            out.append(nc * c['dac'] * (5 * c['worst_ttc'] + 5 * c['ep'] + 2 * c['comfort']) / 12)
        return out
    R['mean_nc_worst_ttc'] = meannc
    def own(d):
        return [c['worlds'][m]['pdms'] for m, c in enumerate(d['scores'])]
    R['own_world'] = own
    def consensus(d):
        C = d['candidates']
        return [-sum(dist(C[i], C[j]) for j in range(len(C)) if j != i) for i in range(len(C))]
    R['consensus'] = consensus
    for eps in (0.02, 0.05, 0.1, 0.2, 0.3):
        def f(d, eps=eps):
            s = R['worst'](d); cons = consensus(d); best = max(s)
            return [(1 if s[i] >= best - eps else 0, cons[i]) for i in range(len(s))]
        R[f'worst+consensus{eps}'] = f
    for q in (1, 2):
        def f(d, q=q):
            out = []
            for c in d['scores']:
                ncs = sorted(w['nc'] for w in c['worlds']); ttcs = sorted(w['ttc'] for w in c['worlds'])
                out.append(ncs[q] * c['dac'] * (5 * ttcs[q] + 5 * c['ep'] + 2 * c['comfort']) / 12)
            return out
        R[f'quantile{q}'] = f
    for wep in (2.0, 8.0):
        R[f'worst_ep{wep}'] = lambda d, wep=wep: [sub(c, 'worst_nc', 'worst_ttc', wep) for c in d['scores']]
    return R

def pick(vals, d):
    # highest value; ties: expected_pdms, then lower mode
    idx = list(range(len(vals)))
    return max(idx, key=lambda i: (vals[i], d['scores'][i]['expected_pdms'], -i))

R = rule_factory()
res = {}
for name, f in R.items():
    res[name] = {d['scene_id']: logged[d['scene_id']][pick(f(d), d)] for d in rows}
res['oracle'] = {d['scene_id']: max(logged[d['scene_id']][m] for m in range(M)) for d in rows}
chosen_check = sum(1 for d in rows if pick(R['worst'](d), d) == d['chosen'])
print(f"# {details}: {len(rows)} scenes, M={M}; 'worst' replay reproduces the planner's choice in {chosen_check}")
base = res[sys.argv[3] if len(sys.argv) > 3 else 'worst']
groups = ['all', 'None', 'Strong', 'Critical']
rng = random.Random(0)
ids = [d['scene_id'] for d in rows]
print('| rule | ' + ' | '.join(groups) + ' | delta all [95%] |')
print('|---|' + '---|' * (len(groups) + 1))
for name, r in res.items():
    cells = []
    for g in groups:
        sel = [i for i in ids if g == 'all' or logged[i]['group'] == g]
        cells.append(f"{100 * sum(r[i] for i in sel) / len(sel):.2f}")
    diffs = [r[i] - base[i] for i in ids]
    boots = sorted(sum(diffs[rng.randrange(len(diffs))] for _ in diffs) / len(diffs) for _ in range(1000))
    cells.append(f"{100*sum(diffs)/len(diffs):+.2f} [{100*boots[25]:+.2f}, {100*boots[975]:+.2f}]")
    print(f"| {name} | " + ' | '.join(cells) + ' |')
