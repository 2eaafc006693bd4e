# Wall-time estimate of an MJX statistics call from the kinematic per-lane step counts (docs/mjx_statistics.md).
# usage: python docs/mjx_estimate.py docs/results/exp2_ablations_lanes.csv code
import csv, numpy as np, sys
def cost_us(w):  # measured MJX NIMM per control step on this 2-core CPU (issue 20): 1->235, 8->513, 60->2400
    xs=[1,8,60]; ys=[235,513,2400]
    return float(np.interp(w, xs, ys, right=ys[-1] + (w-60)*(2400-513)/52))
def bucket(n, full):
    w=2
    while w<n: w*=2
    return min(w, full)
def est(T, chunk=100_000):
    T=np.asarray(T); B=len(T); tot=0; c=0; chunks=0
    while (T > c).any():
        n=int((T>c).sum()); w=bucket(n,B) 
        tot += chunk*cost_us(w)*1e-6; c+=chunk; chunks+=1
    return tot, chunks
rows=list(csv.DictReader(open(sys.argv[1])))
variants=sys.argv[2].split(',')
T=[int(r['total_steps']) for r in rows if r['variant'] in variants]
tot,ch=est(T)
print(f"{sys.argv[1]} {variants}: lanes {len(T)}, max lane steps {max(T)}, sum lane-steps {sum(T)}, chunks {ch}, est wall {tot:.0f} s = {tot/60:.1f} min (one process alone)")
