# PREPARED, NOT RUN: no device machine could be started in the session of issue 20 (see docs/mjx_amos_cost.md).
# Run from the repository root on the device with OUT set: bash docs/results/mjx_amos_device_command.sh
# one device command: calibration, cost breakdown, candidate choice, reduced 60-seed Exp. 3 study
set -o pipefail
export PYTHONUNBUFFERED=1 XLA_PYTHON_CLIENT_PREALLOCATE=false
T0=$(date +%s); el(){ echo $(( $(date +%s) - T0 )); }
R=$OUT/r; mkdir -p $R
pack(){ tar -czf $OUT/results.tgz -C $OUT r 2>/dev/null; }
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader > $R/gpu.txt; cat $R/gpu.txt; git rev-parse HEAD 2>/dev/null || cat COMMIT
G_before="--geometry walls=box --geometry max_contact_points=-1 --geometry ls_iterations=8 --geometry iterations=5 --geometry substeps=0"
G_B="--geometry walls=plane --geometry max_contact_points=16 --geometry ls_iterations=4 --geometry iterations=2 --geometry substeps=0"
G_C="--geometry walls=plane --geometry max_contact_points=16 --geometry ls_iterations=4 --geometry iterations=1 --geometry substeps=0"
G_D="--geometry walls=plane --geometry max_contact_points=16 --geometry ls_iterations=4 --geometry iterations=2 --geometry substeps=5"
for v in before B C D; do g=G_$v
  XLA_PYTHON_CLIENT_MEM_FRACTION=0.1 timeout 150 python -m experiments.calibrate_amos ${!g} --json $R/cal_$v.json > $R/cal_$v.log 2>&1 &
done; wait; echo "calibration done at $(el) s"
for v in before B C D; do echo "== $v"; grep -v warp $R/cal_$v.log | tail -9; done; pack
V=before,walls=plane,max_contact_points=16,ls_iterations=4,iterations=2,iterations=1,substeps=5,A=plane+K16,B=A+ls4+it2,C=A+ls4+it1,D=B+substeps5
timeout 240 python -m experiments.amos_cost --lanes 16 --steps 10 --repeats 3 --threads 12 --variants $V --components before --contacts A=plane+K16 --census-steps 400 --json $R/cost16.json > $R/cost16.log 2>&1; echo "cost16 rc $? at $(el) s"; grep -v "compiled\|warp" $R/cost16.log | head -45; pack
CHOSEN=$(python - <<PY
import json, os
R = "$R"
b = json.load(open(R + "/cal_before.json"))
mx, t = 0, {"D": 1, "C": 2, "B": 3}
try:
    c16 = json.load(open(R + "/cost16.json"))
    t = {v: c16["variants"][n]["us_per_step"] for v, n in (("B", "B=A+ls4+it2"), ("C", "C=A+ls4+it1"), ("D", "D=B+substeps5"))}
    mx = max(v["active_max"] for v in c16["contacts"].values())
except Exception:
    pass
def ok(v):
    try:
        c = json.load(open(R + "/cal_" + v + ".json"))
    except Exception:
        return False
    return (c["ok"] and abs(c["speed_u0"] / b["speed_u0"] - 1) <= 0.05 and abs(c["yaw_per_u"] / b["yaw_per_u"] - 1) <= 0.05
            and abs(c["speed_drop"] - b["speed_drop"]) <= 0.05 and mx <= 16)
good = sorted((t[v], v) for v in t if ok(v))
print(good[0][1] if good else "before")
PY
); CHOSEN=${CHOSEN:-before}; echo "chosen: $CHOSEN at $(el) s"; echo $CHOSEN > $R/chosen.txt; g=G_$CHOSEN
BUD=$(( 480 - $(el) )); [ $BUD -lt 120 ] && BUD=120; echo "study budget $BUD s"
python -m experiments.mjx_study exp3 --physics mjx --seeds 60 --epoch-cap 2000 --budget-s $BUD --chunk-steps 1000 ${!g} --checkpoint-dir ck --json $R/study.json > $R/study.log 2>&1; echo "study rc $? at $(el) s"; grep -v warp $R/study.log | tail -20
tar -czf $R/ck.tgz ck; pack; ls -la $OUT
