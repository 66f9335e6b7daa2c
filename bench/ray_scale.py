# `python bench/ray_scale.py [samples]` (needs fastcharge and ray installed).
# Ray scaling: the same sweep on a local Ray instance given 1 and then 2 CPUs (fresh instance each).
import json, sys, time, fastcharge as fc, ray
spec = fc.montecarlo_spec(candidates=["mpc+ekf"], samples=int(sys.argv[1]) if len(sys.argv) > 1 else 8)
out = {}
for cpus in (1, 2):
    ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
    t = time.time(); r = fc.sweep(spec, engine="ray", tasks=spec["samples"]); out[cpus] = time.time() - t
    ray.shutdown()
    print(cpus, "CPUs:", round(out[cpus], 1), "s", flush=True)
t = time.time(); l = fc.sweep(spec); tl = time.time() - t
print("local (2 threads):", round(tl, 1), "s; same summary:", l.summary_csv == r.summary_csv)
print("speed-up 1 → 2 CPUs:", round(out[1] / out[2], 2))
