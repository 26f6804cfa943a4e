# Medians of an alternated bench ppo log (docs/experiments/scaling/lighter-policy-half-2026-12-24.log): python3 ab_stats.py LOG
import sys,re,statistics as st
d={'new':[],'base':[]}; rounds=[]
for l in open(sys.argv[1]):
    if l.startswith('#'): rounds.append({'new':[],'base':[]}); continue
    if not l.startswith(('new ','base ')) or 'median' not in l: continue
    n=[float(x) for x in re.findall(r'median (\d+)',l)]; r=float(re.findall(r'([0-9.]+)× 1 thread',l)[1])
    rounds[-1][l.split()[0]].append((n[0],n[1],r))
def show(name, d):
    for k in ('base','new'):
        v=d[k]
        if not v: return
        print(f"{name} {k}: n {len(v)} 1t {st.median(x[0] for x in v)/1e3:.0f}k 2t {st.median(x[1] for x in v)/1e3:.0f}k ratio median {st.median(x[2] for x in v):.2f} range {min(x[2] for x in v):.2f}-{max(x[2] for x in v):.2f}, >=1.70: {sum(x[2]>=1.70 for x in v)}")
    p1=[n[0]/b[0] for b,n in zip(d['base'],d['new'])]; p2=[n[1]/b[1] for b,n in zip(d['base'],d['new'])]
    print(f"{name} pairs new/base: 1t median {st.median(p1):.3f} ({min(p1):.2f}-{max(p1):.2f}), 2t median {st.median(p2):.3f} ({min(p2):.2f}-{max(p2):.2f})")
allr={'new':[],'base':[]}
for i,r in enumerate(rounds):
    if r['new']: show(f"round {i}", r); allr['new']+=r['new']; allr['base']+=r['base']
show("pooled", allr)
