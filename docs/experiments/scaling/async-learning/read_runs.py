# One line per run for summary.log: python3 read_runs.py RUN/progress.csv ...
import csv, sys, collections
def at(rows, t):
    c = [r for r in rows if int(r['timesteps']) <= t]
    return float(c[-1]['charts/steps_per_fall']) if c else float('nan')
for path in sys.argv[1:]:
    rows = list(csv.DictReader(open(path)))
    name = path.split('/')[-2]
    late = [float(r['charts/steps_per_fall']) for r in rows if 900000 < int(r['timesteps']) <= 1000000]
    f = lambda k: sum(float(r[k]) for r in rows if r[k] not in ('', 'nan')) / max(1, sum(1 for r in rows if r[k] not in ('', 'nan')))
    lags = collections.Counter(int(float(r['charts/policy_lag_max'])) for r in rows if r['charts/policy_lag_max'] not in ('',))
    print(f"{name}: 200k {at(rows,200000):.0f} 500k {at(rows,500000):.0f} 1M {at(rows,1000000):.0f}; 900k-1M mean {sum(late)/max(1,len(late)):.0f}; "
          f"{len(rows)} updates, last {rows[-1]['timesteps']} at {float(rows[-1]['time_elapsed']):.0f} s; lag mean {f('charts/policy_lag_mean'):.2f} max {dict(sorted(lags.items()))}; "
          f"kl {f('losses/approx_kl'):.4f} clip {f('losses/clipfrac'):.3f} capped {f('losses/stale_capped'):.3f}; entropy end {float(rows[-1]['losses/entropy']):.2f}")
