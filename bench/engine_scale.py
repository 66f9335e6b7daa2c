# `python bench/engine_scale.py [samples]` (needs fastcharge, ray and dask[distributed]).
# The same MPC + EKF sweep on the local engine, on a local Ray instance given 1 and then 2
# CPUs, and on a local Dask cluster of 1 and then 2 single-threaded worker processes (each
# warmed by a small sweep first), then on the Dask cluster `sweep` starts and closes itself.
# Prints a JSON report of the wall times (s) and checks every summary equals the local one.
import json
import sys
import time

import fastcharge as fc


def timed(f):
    t = time.perf_counter()
    r = f()
    return time.perf_counter() - t, r


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 24
    spec = fc.montecarlo_spec(candidates=["mpc+ekf"], samples=n)
    warm = fc.montecarlo_spec(candidates=["pid+open-loop"], samples=2, soc_target=0.2)
    out = {"samples": n}
    out["local_2_threads_s"], local = timed(lambda: fc.sweep(spec))
    same = []
    import ray

    for cpus in (1, 2):
        ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
        fc.sweep(warm, engine="ray")
        out[f"ray_{cpus}_cpu_s"], r = timed(lambda: fc.sweep(spec, engine="ray"))
        same.append(r.summary_csv == local.summary_csv)
        ray.shutdown()
    from dask.distributed import Client, LocalCluster

    for w in (1, 2):
        with LocalCluster(n_workers=w, threads_per_worker=1, dashboard_address=None) as c, Client(c):
            fc.sweep(warm, engine="dask")
            out[f"dask_{w}_worker_s"], r = timed(lambda: fc.sweep(spec, engine="dask"))
            same.append(r.summary_csv == local.summary_csv)
    out["dask_own_cluster_s"], r = timed(lambda: fc.sweep(spec, engine="dask"))
    same.append(r.summary_csv == local.summary_csv)
    out["ray_speedup_1_to_2"] = out["ray_1_cpu_s"] / out["ray_2_cpu_s"]
    out["dask_speedup_1_to_2"] = out["dask_1_worker_s"] / out["dask_2_worker_s"]
    out["same_summary_everywhere"] = all(same)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":  # Dask's worker processes import this file
    main()
