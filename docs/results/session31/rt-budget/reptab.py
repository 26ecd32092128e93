import sys, json, statistics as st, re, glob
lock = {s: json.load(open(f'docs/results/session30/load2/lockstep/{sys.argv[1]}-s{s}/summary.json'))['rel_rmse_m'] for s in range(1, 6)}
for f in sys.argv[2:]:
    rows = {}
    for line in open(f):
        name, rm, last, apc, relc = line.split()[:5]
        s = int(re.search(r'_s(\d+)_r', name).group(1))
        rows.setdefault(s, []).append(float(rm) / lock[s])
    print(f, ' '.join(f"s{s}:{st.mean(v):.3f}[{min(v):.2f}-{max(v):.2f}]" for s, v in sorted(rows.items())),
          'mean', round(st.mean(x for v in rows.values() for x in v), 3), 'within1.1', sum(x <= 1.1 for v in rows.values() for x in v), '/', sum(len(v) for v in rows.values()))
