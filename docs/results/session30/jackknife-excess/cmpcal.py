import json, glob, sys, statistics as st, os
base = json.load(open('/work/main/docs/results/session26/calibration/results.json'))
runs = sys.argv[1]
for lvl in (1, 2, 4, 6, 8):
    scen = f"paper_noise_{lvl}db"
    rows = []
    for i in range(1, 11):
        f = f"{runs}/{scen}-t300-ours-s{i}-drawn/summary.json"
        if not os.path.exists(f.replace("summary.json", "bench.ok")): continue
        s = json.load(open(f)); b = base[scen]['ours (bayes)'][i-1]
        rows.append((s['rel_rmse_m'], b['rmse_m'], s['ap_coverage95'], b['ap_cov95'], s['rel_coverage95'], b['rel_cov95']))
    if rows:
        print(scen, len(rows), "rmse %.3f/%.3f AP cov %.3f/%.3f rel cov %.3f/%.3f" % tuple(st.mean(r[k] for r in rows) for k in range(6)))
