# One line per run for summary.log, then falls pooled per configuration:
#   python3 read_runs.py RUN/progress.csv ...   (or the committed NAME-seedS-progress.csv files)
# charts/steps_per_fall is a window of ten updates; with no fall in it the figure is the window's
# steps (a bound, 40,960 at 4,096-step updates), so averaging it mixes bounds with estimates. The
# pooled figures rebuild each update's falls from that window and divide summed steps by summed
# falls over a span (a span with no fall prints ">= steps").
import collections, csv, re, sys

WINDOW = 10  # FALL_WINDOW_UPDATES in learner/src/core/mod.rs
SPANS = ((500_000, 1_000_000), (900_000, 1_000_000))


def name_of(path):
    parts = path.split('/')
    return parts[-2] if parts[-1] == 'progress.csv' else re.sub(r'-progress\.csv$', '', parts[-1])


def per_update(rows):
    """(timesteps, steps, falls) of each update, checked against the reported steps per fall."""
    out, prev_t, prev_window = [], 0, 0
    for r in rows:
        t, window = int(r['timesteps']), int(float(r['charts/falls_window']))
        leaving = out[-WINDOW][2] if len(out) >= WINDOW else 0
        falls = window - prev_window + leaving
        out.append((t, t - prev_t, falls))
        prev_t, prev_window = t, window
        steps = sum(u[1] for u in out[-WINDOW:])
        reported = float(r['charts/steps_per_fall'])
        if falls < 0 or abs(steps / max(1, window) - reported) > 1e-6 * reported + 1e-6:
            sys.exit(f"iteration {r['iteration']}: the rebuilt window ({steps} steps, {window} falls) "
                     f"does not give the reported {reported}")
    return out


def pooled(updates, lo, hi):
    span = [u for u in updates if lo < u[0] <= hi]
    return sum(u[1] for u in span), sum(u[2] for u in span)


def ratio(steps, falls):
    return f"{steps / falls:.0f}" if falls else f">= {steps}"


def at(rows, t):
    c = [r for r in rows if int(r['timesteps']) <= t]
    return float(c[-1]['charts/steps_per_fall']) if c else float('nan')


groups = collections.defaultdict(list)
for path in sys.argv[1:]:
    rows = list(csv.DictReader(open(path)))
    name = name_of(path)
    updates = per_update(rows)
    late = [float(r['charts/steps_per_fall']) for r in rows if 900000 < int(r['timesteps']) <= 1000000]
    f = lambda k: sum(float(r[k]) for r in rows if r.get(k, '') not in ('', 'nan')) / max(1, sum(1 for r in rows if r.get(k, '') not in ('', 'nan')))
    lags = collections.Counter(int(float(r['charts/policy_lag_max'])) for r in rows if r['charts/policy_lag_max'] not in ('',))
    spans = [pooled(updates, lo, hi) for lo, hi in SPANS]
    groups[re.sub(r'-seed\d+', '', name)].append((name, spans))
    print(f"{name}: 200k {at(rows,200000):.0f} 500k {at(rows,500000):.0f} 1M {at(rows,1000000):.0f}; 900k-1M mean {sum(late)/max(1,len(late)):.0f}; "
          + "; ".join(f"pooled {lo//1000}k-{hi//1000}k {s} steps {n} falls {ratio(s, n)}" for (lo, hi), (s, n) in zip(SPANS, spans)) + "; "
          f"{len(rows)} updates, last {rows[-1]['timesteps']} at {float(rows[-1]['time_elapsed']):.0f} s; lag mean {f('charts/policy_lag_mean'):.2f} max {dict(sorted(lags.items()))}; "
          f"kl {f('losses/approx_kl'):.4f} clip {f('losses/clipfrac'):.3f} capped {f('losses/stale_capped'):.3f}; entropy end {float(rows[-1]['losses/entropy']):.2f}")
for key, runs in groups.items():
    if len(runs) > 1:
        for i, (lo, hi) in enumerate(SPANS):
            s, n = sum(r[1][i][0] for r in runs), sum(r[1][i][1] for r in runs)
            per_seed = ", ".join(str(r[1][i][1]) for r in runs)
            print(f"{key} ({len(runs)} runs: {', '.join(r[0] for r in runs)}) {lo//1000}k-{hi//1000}k: "
                  f"{s} steps, {n} falls ({per_seed}), {ratio(s, n)} steps per fall")
