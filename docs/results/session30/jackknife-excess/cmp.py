import json, glob, sys, statistics as st
base = json.load(open('/work/main/docs/results/session27/accuracy/results.json'))
runs = sys.argv[1]; scen = sys.argv[2]
rows = []
for i in range(1, 11):
    f = f"{runs}/{scen}-t300-ours-s{i}/summary.json"
    try: s = json.load(open(f))
    except Exception: continue
    b = base[scen]['ours (bayes)'][i-1]
    rows.append((i, s['rel_rmse_m'], b['rmse_m'], s['rel_rmse_final_m'], b['rmse_final_m'], s['ap_coverage95'], b['ap_cov95'], s['rel_coverage95'], b['rel_cov95']))
for r in rows: print(r[0], " ".join(f"{v:.3f}" for v in r[1:]))
n=len(rows)
print("mean  rmse %.3f/%.3f  last %.3f/%.3f  AP cov %.3f/%.3f  rel cov %.3f/%.3f" % tuple(st.mean(r[k] for r in rows) for k in range(1,9)))
