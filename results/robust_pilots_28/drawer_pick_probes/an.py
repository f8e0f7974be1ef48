import csv, json, os, numpy as np
runs = ["drawer__critiq+retry__0", "drawer__critiq+retry__1", "drawer__critiq+retry__2",
        "drawer__retry__0", "drawer__retry__1", "drawer__retry__2"]
P = ["rs20", "rs50", "damp4"]
T = ["drawer_friction_4", "actuator_gain_0.5", "obs_noise_0.0025"]
allx = {p: [] for p in P}; ally = []
for run in runs:
    rob = {int(r["round"]): r for r in csv.DictReader(open(f"/work/rounds27/{run}/rounds_robust.csv"))}
    met = {int(r["round"]): r for r in csv.DictReader(open(f"/work/rounds27/{run}/metrics.csv"))}
    pick = json.load(open(f"/work/rounds27/{run}/final.json"))["best_round"]
    print("==", run, "pick", pick)
    rows = []
    for k in sorted(rob):
        px = {p: json.load(open(f"/work/proxy28/{run}/round_{k:03d}/{p}/final.json"))["success_rate"] for p in P}
        t = [float(rob[k][x]) for x in T]
        v = float(met[k]["eval/val_success"]); ret = float(met[k]["eval/val_return"])
        rows.append((k, v, ret, px, t))
        if v >= 0.95:
            for p in P: allx[p].append(px[p])
            ally.append(np.mean(t))
        print(k, f"{v:.2f} {ret:6.2f}", " ".join(f"{px[p]:.2f}" for p in P), "|", " ".join(f"{x:.2f}" for x in t), "<-" if k == pick else "")
    # selection: best val, ties by proxy (then return)
    best = max(r[1] for r in rows)
    for p in P:
        cand = [r for r in rows if r[1] == best]
        r = max(cand, key=lambda r: (r[3][p], r[2]))
        print(f"  pick by val then {p}: round {r[0]} ->", " ".join(f"{x:.2f}" for x in r[4]))
for p in P:
    print(p, "corr with mean test-perturbation success over rounds at val>=0.95:", np.corrcoef(allx[p], ally)[0, 1].round(2), len(ally))
