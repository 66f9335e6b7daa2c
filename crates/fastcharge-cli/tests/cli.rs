//! The command line: results written whole, bad input named, nothing written on error.
use std::process::Command;

fn fc() -> Command {
    Command::new(env!("CARGO_BIN_EXE_fastcharge"))
}

#[test]
fn simulate_writes_timeseries_summary_and_plot() {
    let dir = std::env::temp_dir().join(format!("fc-cli-{}", std::process::id()));
    let out = fc()
        .args([
            "simulate",
            "--current",
            "6",
            "--until-soc",
            "0.3",
            "--grid",
            "paper",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let mut lines = csv.lines();
    // the header is the one table of columns (its open-loop part)
    let header: Vec<&str> = fastcharge::columns::of_run(false).map(|c| c.name).collect();
    assert_eq!(lines.next().unwrap(), header.join(","));
    assert_eq!(header[6], "soc");
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert!(rows.len() > 250 && rows.iter().all(|r| r.iter().all(|v| v.is_finite())));
    assert!((rows.last().unwrap()[6] - 0.3).abs() < 2e-3);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["summary"]["end_reason"]["reason"], "soc_target");
    assert!(std::fs::metadata(dir.join("plot.png")).unwrap().len() > 10_000);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_input_is_named_and_writes_nothing() {
    let dir = std::env::temp_dir().join(format!("fc-cli-bad-{}", std::process::id()));
    for (args, needle) in [
        (
            vec!["simulate", "--current", "6", "--soc-start", "1.5"],
            "soc_start",
        ),
        (vec!["simulate", "--cccv", "6"], "--cccv"),
        (
            vec!["simulate", "--current", "6", "--grid", "1,2,3,4"],
            "grid.radial_intervals",
        ),
        (
            vec!["simulate", "--current", "6", "--r-out=-3"],
            "r_out_k_per_w",
        ),
        (
            vec!["simulate", "--current", "6", "--cell", "nonexistent.toml"],
            "--cell",
        ),
        (
            vec!["simulate", "--current", "6", "--capacity-ah", "0"],
            "capacity.capacity_ah",
        ),
        // issue 8 item 5: out of the model's physical range at t = 0
        (vec!["simulate", "--current", "1000"], "nothing written"),
        (
            vec!["simulate", "--current", "6", "--capacity-ah", "1e-4"],
            "capacity.capacity_ah",
        ),
        (
            vec!["simulate", "--current", "6", "--capacity-ah", "1e4"],
            "capacity.capacity_ah",
        ),
        (vec!["simulate", "--current", "200"], "nothing written"),
        (vec!["simulate", "--cccv", "500,4.2"], "nothing written"),
        (
            vec!["simulate", "--current", "6", "--until-soc", "0.05"],
            "above soc_start",
        ),
        // item 8: negative numbers are values, named by the check that refuses them
        (
            vec!["simulate", "--current", "6", "--r-out", "-1"],
            "r_out_k_per_w",
        ),
        (
            vec!["simulate", "--current", "6", "--duration", "-5"],
            "duration_s",
        ),
        (
            vec!["simulate", "--current", "6", "--duration", "1e308"],
            "1e308",
        ),
    ] {
        let out = fc().args(&args).arg("--out").arg(&dir).output().unwrap();
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
        assert!(!dir.join("timeseries.csv").exists());
    }
    // a JSON file given without `pybamm:` says what was expected
    let json = std::env::temp_dir().join(format!("fc-cli-set-{}.json", std::process::id()));
    std::fs::write(&json, "{}").unwrap();
    let out = fc()
        .args(["simulate", "--current", "6", "--cell"])
        .arg(&json)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("pybamm:"), "{err}");
    std::fs::remove_file(&json).ok();
}

/// A test's scratch directory, removed when the test ends, passed or failed (Drop runs on
/// the unwind of a failed assert), so runs leave nothing in the temp directory.
struct Scratch(std::path::PathBuf);

impl std::ops::Deref for Scratch {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::ffi::OsStr> for Scratch {
    fn as_ref(&self) -> &std::ffi::OsStr {
        self.0.as_os_str()
    }
}

impl AsRef<std::path::Path> for Scratch {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        std::fs::remove_dir_all(&self.0).ok();
    }
}

fn tmp(name: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("fc-cli-{name}-{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

/// A run's summary.json under `d`.
fn summary_of(d: &std::path::Path, dir: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(d.join(dir).join("summary.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn run(args: &[&str], dir: &std::path::Path) -> (bool, String, String) {
    let out = fc().args(args).current_dir(dir).output().unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Issue 8 item 1: counts are bounded by name (a huge --jobs spawned thousands of threads).
#[test]
fn huge_job_counts_are_refused_by_name() {
    let d = tmp("jobs");
    for jobs in ["18446744073709551615", "0", "257"] {
        let (ok, _, err) = run(&["paper", "--jobs", jobs, "--out", "p"], &d);
        assert!(
            !ok && err.contains("--jobs") && err.contains("256"),
            "{jobs}: {err}"
        );
        assert!(!d.join("p").exists());
    }
}

/// Item 4: stop rules are checked inside a profile's rows, as for a constant current.
#[test]
fn profile_stop_rules_apply_inside_rows() {
    let d = tmp("profile");
    std::fs::write(d.join("long.csv"), "time_s,current_A\n0,6\n36000,6\n").unwrap();
    let (ok, out, err) = run(
        &[
            "simulate",
            "--profile",
            "long.csv",
            "--until-soc",
            "0.8",
            "--out",
            "a",
        ],
        &d,
    );
    assert!(ok, "{err}");
    assert!(out.contains("SOC target reached"), "{out}");
    let (ok, cc, err) = run(
        &[
            "simulate",
            "--current",
            "6",
            "--until-soc",
            "0.8",
            "--out",
            "b",
        ],
        &d,
    );
    assert!(ok, "{err}");
    let end = |dir: &str| {
        summary_of(&d, dir)["summary"]["charge_time_s"]
            .as_f64()
            .unwrap()
    };
    assert!(
        (end("a") - end("b")).abs() <= 1.0,
        "{} vs {}: {cc}",
        end("a"),
        end("b")
    );
    std::fs::write(d.join("short.csv"), "time_s,current_A\n0,1\n1000,1\n").unwrap();
    let (ok, out, err) = run(
        &[
            "simulate",
            "--profile",
            "short.csv",
            "--duration",
            "10",
            "--out",
            "c",
        ],
        &d,
    );
    assert!(ok, "{err}");
    assert!(out.contains("duration reached (10 s)"), "{out}");
    assert!((end("c") - 10.0).abs() < 1e-9);
    // a profile written with a byte-order mark (as spreadsheet programs do) reads
    std::fs::write(d.join("bom.csv"), "\u{feff}time_s,current_A\n0,6\n100,6\n").unwrap();
    let (ok, _, err) = run(&["simulate", "--profile", "bom.csv", "--out", "e"], &d);
    assert!(ok, "{err}");
}

/// Item 6: a CCCV stops at --until-voltage too; the CV cut-off is a C-rate.
#[test]
fn cccv_honours_until_voltage() {
    let d = tmp("cccv");
    let (ok, out, err) = run(
        &[
            "simulate",
            "--cccv",
            "6,4.2",
            "--until-voltage",
            "3.5",
            "--out",
            "a",
        ],
        &d,
    );
    assert!(ok, "{err}");
    assert!(out.contains("voltage limit reached (3.5"), "{out}");
}

/// Item 3: a result directory holds one run's complete set or an error; nothing but a
/// result directory or a regular file is replaced; no temporaries are left.
#[test]
fn results_are_written_whole_or_not_at_all() {
    let d = tmp("atomic");
    let sim = |out: &str, extra: &[&str]| {
        let mut a = vec![
            "simulate",
            "--current",
            "6",
            "--until-soc",
            "0.2",
            "--out",
            out,
        ];
        a.extend_from_slice(extra);
        run(&a, &d)
    };
    // a first run, then a second into the same directory replaces it whole
    assert!(sim("r", &[]).0);
    std::fs::write(d.join("r").join("plot.svg"), "stale").unwrap();
    assert!(sim("r", &["--r-out", "4.2"]).0);
    assert_ne!(
        std::fs::read_to_string(d.join("r/plot.svg")).unwrap(),
        "stale"
    );
    // a failing run leaves the earlier result as it was
    let before = std::fs::read(d.join("r/timeseries.csv")).unwrap();
    let (ok, _, _) = run(&["simulate", "--current", "1000", "--out", "r"], &d);
    assert!(!ok);
    assert_eq!(std::fs::read(d.join("r/timeseries.csv")).unwrap(), before);
    // a directory with other files, a regular file: refused, untouched
    std::fs::create_dir_all(d.join("mine")).unwrap();
    std::fs::write(d.join("mine/notes.txt"), "keep").unwrap();
    let (ok, _, err) = sim("mine", &[]);
    assert!(!ok && err.contains("did not write"), "{err}");
    assert_eq!(
        std::fs::read_to_string(d.join("mine/notes.txt")).unwrap(),
        "keep"
    );
    std::fs::write(d.join("file"), "keep").unwrap();
    let (ok, _, err) = sim("file", &[]);
    assert!(!ok && err.contains("not a directory"), "{err}");
    // export-cell: a symlink or a directory is not replaced, no temporary is left
    std::os::unix::fs::symlink("file", d.join("link")).unwrap();
    let (ok, _, err) = run(&["export-cell", "--out", "link"], &d);
    assert!(!ok && err.contains("not a regular file"), "{err}");
    assert!(std::fs::symlink_metadata(d.join("link"))
        .unwrap()
        .file_type()
        .is_symlink());
    let (ok, _, err) = run(&["export-cell", "--out", "mine"], &d);
    assert!(!ok && err.contains("mine"), "{err}");
    assert!(run(&["export-cell", "--out", "cell.toml"], &d).0);
    let leftovers: Vec<String> = std::fs::read_dir(&d)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "temporaries left: {leftovers:?}");
}

/// Items 6 and 8: validate names what is wrong with its reference folder, the flag wins
/// over the environment, and an OS error is printed once.
#[test]
fn validate_refuses_empty_reference_and_the_flag_wins() {
    let d = tmp("validate");
    std::fs::create_dir_all(d.join("empty/vtc5a-measured")).unwrap();
    let out = fc()
        .args(["validate", "--reference", "empty", "--out", "v"])
        .env("FASTCHARGE_REFERENCE", d.join("nowhere"))
        .current_dir(&d)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("holds no measured charges") && err.contains("empty"),
        "{err}"
    );
    assert!(!d.join("v").exists());
    let (ok, _, err) = run(&["simulate", "--profile", "missing.csv", "--out", "x"], &d);
    assert!(!ok && err.contains("missing.csv"), "{err}");
    assert_eq!(err.matches("No such file").count(), 1, "{err}");
}

/// Found by a hostile probe: a profile that ends far in the future neither crashes nor runs
/// forever (the default horizon holds for profiles, rows are integrated in chunks).
#[test]
fn far_future_profiles_are_bounded() {
    let d = tmp("far");
    for end in ["1e12", "1e308"] {
        std::fs::write(d.join("p.csv"), format!("time_s,current_A\n0,6\n{end},6\n")).unwrap();
        let (ok, out, err) = run(&["simulate", "--profile", "p.csv", "--out", "o"], &d);
        assert!(ok, "{end}: {err}");
        assert!(out.contains("voltage limit reached"), "{end}: {out}");
    }
    // a profile point out of the model's temperature range is refused with its row
    std::fs::write(
        d.join("t.csv"),
        "time_s,current_A,T_surf_C\n0,6,20\n10,6,1e6\n",
    )
    .unwrap();
    let (ok, _, err) = run(
        &[
            "simulate",
            "--profile",
            "t.csv",
            "--measured-surface-temperature",
            "--out",
            "o2",
        ],
        &d,
    );
    assert!(
        !ok && err.contains("line 3") && err.contains("1000000"),
        "{err}"
    );
    // the ambient range's ends convert inside it
    let (ok, _, err) = run(
        &[
            "simulate",
            "--current",
            "0.1",
            "--duration",
            "10",
            "--ambient-c=-70",
            "--out",
            "o3",
        ],
        &d,
    );
    assert!(ok, "{err}");
}

/// A discharge stops at its targets from above, and at the cell's lower voltage by default.
#[test]
fn discharges_stop_at_their_targets() {
    let d = tmp("discharge");
    let summary = |dir: &str| summary_of(&d, dir);
    let (ok, _, err) = run(
        &[
            "simulate",
            "--current=-6",
            "--soc-start",
            "0.9",
            "--until-voltage",
            "3.6",
            "--out",
            "a",
        ],
        &d,
    );
    assert!(ok, "{err}");
    let s = summary("a");
    assert_eq!(s["summary"]["end_reason"]["reason"], "voltage_limit");
    assert!(
        s["summary"]["charge_time_s"].as_f64().unwrap() > 60.0,
        "{s}"
    );
    let (ok, _, err) = run(
        &[
            "simulate",
            "--current=-6",
            "--soc-start",
            "0.9",
            "--until-soc",
            "0.5",
            "--out",
            "b",
        ],
        &d,
    );
    assert!(ok, "{err}");
    let s = summary("b");
    assert_eq!(s["summary"]["end_reason"]["reason"], "soc_target");
    assert!(
        (s["summary"]["soc_end"].as_f64().unwrap() - 0.5).abs() < 2e-3,
        "{s}"
    );
    let (ok, _, err) = run(
        &[
            "simulate",
            "--current=-6",
            "--soc-start",
            "0.9",
            "--out",
            "c",
        ],
        &d,
    );
    assert!(ok, "{err}");
    let s = summary("c");
    assert_eq!(s["summary"]["end_reason"]["reason"], "voltage_limit", "{s}");
    let v = s["summary"]["end_reason"]["voltage_v"].as_f64().unwrap();
    assert!((2.4..=2.5).contains(&v), "stops at the cell's 2.5 V: {v}");
}

/// A user's files inside an earlier result directory are never deleted: the directory is
/// replaced only while it holds exactly the files its marker lists.
#[test]
fn user_files_in_a_result_directory_are_kept() {
    let d = tmp("userfiles");
    let sim = || {
        run(
            &[
                "simulate",
                "--current",
                "6",
                "--until-soc",
                "0.15",
                "--out",
                "R",
            ],
            &d,
        )
    };
    assert!(sim().0);
    assert!(sim().0, "a result directory is replaced by the next run");
    std::fs::write(d.join("R/notes.txt"), "important").unwrap();
    let (ok, _, err) = sim();
    assert!(
        !ok && err.contains("notes.txt") && err.contains("did not write"),
        "{err}"
    );
    assert_eq!(
        std::fs::read_to_string(d.join("R/notes.txt")).unwrap(),
        "important"
    );
    std::fs::remove_file(d.join("R/notes.txt")).unwrap();
    std::fs::create_dir_all(d.join("R/keep")).unwrap();
    std::fs::write(d.join("R/keep/a"), "x").unwrap();
    let (ok, _, err) = sim();
    assert!(!ok && err.contains("keep"), "{err}");
    assert!(d.join("R/keep/a").exists());
    // a temporary of a run that was killed (its process gone) is removed by the next run
    std::fs::create_dir_all(d.join(".S.partial-999999999-0")).unwrap();
    assert!(
        run(
            &[
                "simulate",
                "--current",
                "6",
                "--until-soc",
                "0.15",
                "--out",
                "S"
            ],
            &d
        )
        .0
    );
    assert!(!d.join(".S.partial-999999999-0").exists());
}

/// Found by a second probe: input files that are not regular files are refused at once (a
/// FIFO blocked, /dev/zero filled the memory); a CCCV discharge is named; a step written as
/// two rows at one time is refused; a discharge never reports a voltage outside the window.
#[test]
fn odd_files_and_protocols_are_named() {
    let d = tmp("odd");
    assert!(Command::new("mkfifo")
        .arg(d.join("fifo"))
        .status()
        .unwrap()
        .success());
    let (ok, _, err) = run(&["simulate", "--profile", "fifo", "--out", "a"], &d);
    assert!(!ok && err.contains("not a regular file"), "{err}");
    let (ok, _, err) = run(&["simulate", "--current", "6", "--cell", "/dev/zero"], &d);
    assert!(!ok && err.contains("not a regular file"), "{err}");
    let (ok, _, err) = run(&["simulate", "--cccv", "-6,2.5", "--out", "b"], &d);
    assert!(
        !ok && err.contains("cccv current_a") && err.contains("-6"),
        "{err}"
    );
    std::fs::write(
        d.join("s.csv"),
        "time_s,current_A\n0,5\n100,5\n100,-5\n200,-5\n",
    )
    .unwrap();
    let (ok, _, err) = run(&["simulate", "--profile", "s.csv", "--out", "c"], &d);
    assert!(!ok && err.contains("data row 3"), "{err}");
    let (ok, _, err) = run(
        &[
            "simulate",
            "--current=-5",
            "--soc-start",
            "0.9",
            "--grid",
            "2,2,2,2",
            "--out",
            "e",
        ],
        &d,
    );
    if ok {
        let s = summary_of(&d, "e");
        let csv = std::fs::read_to_string(d.join("e/timeseries.csv")).unwrap();
        let min_v = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').nth(2).unwrap().parse::<f64>().unwrap())
            .fold(f64::INFINITY, f64::min);
        assert!(min_v >= 1.5, "{min_v} V in a result: {s}");
    } else {
        assert!(
            err.contains("terminal voltage") || err.contains("stoichiometry"),
            "{err}"
        );
    }
}

/// `cycle` writes its table, summary and figure; its settings are checked by name; the side
/// reactions switch on `simulate`.
#[test]
fn cycle_and_side_reactions_from_the_command_line() {
    let d = tmp("cycle");
    let out = d.join("c");
    let (ok, _, err) = run(
        &[
            "cycle",
            "--controller",
            "cccv15",
            "--cycles",
            "3",
            "--skip",
            "2",
            "--rest-min",
            "5",
            "--grid",
            "8,4,3,4",
            "--out",
            out.to_str().unwrap(),
        ],
        &d,
    );
    assert!(ok, "{err}");
    let csv = std::fs::read_to_string(out.join("cycles.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    // cycles 1 and 3 simulated, rows for the last cycle each covers
    assert_eq!(rows.len(), 2, "{csv}");
    assert!(rows[0].starts_with("CCCV-15A,2,1,") && rows[1].starts_with("CCCV-15A,3,3,"));
    for f in [
        "summary.md",
        "fig_capacity_fade.png",
        "fig_capacity_fade.svg",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    for (args, needle) in [
        (
            vec!["cycle", "--controller", "lqr"],
            "allowed: cccv6, cccv15, pid, mpc, mpc-rti",
        ),
        (vec!["cycle", "--skip", "0"], "--skip"),
        (vec!["cycle", "--grid", "tum"], "conserve the electrolyte"),
        (
            vec!["simulate", "--current", "6", "--side-reactions", "lam"],
            "allowed: none, sei, plating",
        ),
        (
            vec!["simulate", "--current", "6", "--side-potential", "middle"],
            "allowed: distributed, x-average, separator",
        ),
    ] {
        let o = d.join("bad");
        let mut a = args.clone();
        a.extend(["--out", o.to_str().unwrap()]);
        let (ok, _, err) = run(&a, &d);
        assert!(!ok && err.contains(needle), "{args:?}: {err}");
        assert!(!o.exists(), "{args:?} wrote {}", o.display());
    }
    let s = d.join("s");
    let (ok, stdout, err) = run(
        &[
            "simulate",
            "--current",
            "12",
            "--ambient-c",
            "0",
            "--until-soc",
            "0.5",
            "--side-reactions",
            "sei,plating",
            "--out",
            s.to_str().unwrap(),
        ],
        &d,
    );
    assert!(ok, "{err}");
    assert!(stdout.contains("lithium lost: SEI"), "{stdout}");
    let sm = summary_of(&d, "s");
    assert!(
        sm["summary"]["capacity_loss_plating_ah"].as_f64().unwrap() > 0.0,
        "{sm}"
    );
}

/// `montecarlo`: a run and its two shards merged write the same summary; bad settings are
/// refused by their flag's name and write nothing.
#[test]
fn montecarlo_shards_merge_and_bad_settings_are_named() {
    let d = tmp("mc");
    let base = [
        "montecarlo",
        "--controller",
        "pid+ekf,pid+open-loop",
        "--samples",
        "3",
        "--soc-target",
        "0.3",
        "--grid",
        "8,4,2,4",
        "--model-grid",
        "8,4,2,4",
    ];
    let go = |extra: &[&str]| {
        let mut a: Vec<&str> = base.to_vec();
        a.extend_from_slice(extra);
        run(&a, &d)
    };
    let (ok, stdout, err) = go(&["--out", "all"]);
    assert!(ok, "{err}");
    assert!(stdout.contains("violation probability"), "{stdout}");
    for f in [
        "samples.csv",
        "summary.csv",
        "summary.md",
        "timing.md",
        "spec.json",
        "fig_mc_anode_potential.png",
        "fig_mc_core_temperature.svg",
        "fig_mc_scatter.png",
    ] {
        assert!(d.join("all").join(f).is_file(), "{f}");
    }
    for (i, dir) in [(0, "s0"), (1, "s1")] {
        let shard = format!("{i}/2");
        let (ok, _, err) = go(&["--shard", &shard, "--out", dir]);
        assert!(ok, "{err}");
    }
    let (ok, _, err) = run(
        &[
            "montecarlo",
            "--grid",
            "8,4,2,4",
            "--merge",
            "s1,s0",
            "--out",
            "merged",
        ],
        &d,
    );
    assert!(ok, "{err}");
    let read = |p: &str| std::fs::read_to_string(d.join(p)).unwrap();
    assert_eq!(read("all/summary.csv"), read("merged/summary.csv"));
    assert_eq!(read("all/summary.md"), read("merged/summary.md"));
    // one shard alone is not the sweep
    let (ok, _, err) = run(&["montecarlo", "--merge", "s0", "--out", "half"], &d);
    assert!(!ok && err.contains("missing"), "{err}");
    // a merge takes the shards' settings: a run setting beside it is refused by name
    for flag in [
        ["--identify", "foo"],
        ["--heat-std", "-5"],
        ["--shard", "0/2"],
        ["--core-temperature-sigmas", "1"],
    ] {
        let (ok, _, err) = run(
            &[
                "montecarlo",
                "--merge",
                "s1,s0",
                flag[0],
                flag[1],
                "--out",
                "m2",
            ],
            &d,
        );
        assert!(
            !ok && err.contains(flag[0]) && err.contains("--merge"),
            "{err}"
        );
        assert!(!d.join("m2").exists());
    }
    for (extra, name) in [
        (vec!["--shard", "2/2"], "--shard"),
        (vec!["--samples", "0"], "--samples"),
        (vec!["--sigma-voltage-v", "-1"], "--sigma-voltage-v"),
        (vec!["--controller", "lqr+ekf"], "--controller"),
        (vec!["--controller", "mpc+ekf,"], "--controller"),
        (vec!["--mismatch", "r_in=-0.1"], "--mismatch"),
        (vec!["--backoff-sigmas", "-2"], "--backoff-sigmas"),
        (
            vec!["--core-temperature-sigmas", "-1"],
            "--core-temperature-sigmas",
        ),
        (
            vec!["--core-temperature-relative", "2"],
            "--core-temperature-relative",
        ),
        (vec!["--identify", "core"], "--identify"),
        (vec!["--heat-std", "-0.1"], "--heat-std"),
        (vec!["--estimator-grid", "tum"], "--estimator-grid"),
        (vec!["--analyse", "all"], "--analyse"),
        (
            vec!["--analyse", "electrochemical", "--consider", "all"],
            "--analyse (solid_diffusivity: carried by --consider)",
        ),
        (vec!["--estimator-grid", "0,4,3,4"], "--estimator-grid"),
        // identifying needs the parameters carried: the flags that carry them are named
        (
            vec!["--consider", "none"],
            "--consider thermal, thermal+film or all",
        ),
    ] {
        let mut e = extra.clone();
        e.extend(["--out", "bad"]);
        let (ok, _, err) = go(&e);
        assert!(!ok && err.contains(name), "{extra:?}: {err}");
        assert!(!d.join("bad").exists(), "{extra:?} wrote a result");
    }
}

/// Issue 11: `fit` refuses bad flags and data by name; on the measured charges (when the
/// reference data are there) it writes a fitted set that `simulate --cell` and
/// `validate --cell` take.
#[test]
fn fit_names_bad_input_and_writes_a_usable_set() {
    let d = tmp("fit");
    std::fs::write(
        d.join("bad.csv"),
        "time_s,current_A,voltage_V\n0,1,3.5\n1,1,3.6\n",
    )
    .unwrap();
    for (args, want) in [
        (
            vec!["fit", "--params", "thermal,c_cor", "--data", "bad.csv"],
            "c_cor",
        ),
        (
            vec!["fit", "--weights", "v=-1", "--data", "bad.csv"],
            "--weights v: value -1",
        ),
        (
            vec!["fit", "--train-every", "0", "--data", "bad.csv"],
            "--train-every",
        ),
        (
            vec!["fit", "--surface", "measured", "--data", "bad.csv"],
            "no surface-node parameter",
        ),
        (
            vec!["fit", "--weights", "q=1", "--data", "bad.csv"],
            "--weights",
        ),
        (vec!["fit", "--data", "bad.csv"], "T_surf_C"),
        (vec!["fit", "--data", "nowhere"], "nowhere"),
        (vec!["fit", "--data", "bad.csv,bad.csv"], "given twice"),
        // the chamber enters only a modelled surface: the refusal names what was given
        (
            vec![
                "fit",
                "--params",
                "k_pos",
                "--surface",
                "measured",
                "--chamber-by-temperature",
                "--data",
                "bad.csv",
            ],
            "--chamber-by-temperature: needs a modelled or split surface temperature with a positive temperature weight (the chamber enters only there); given --surface measured",
        ),
        (
            vec![
                "fit",
                "--weights",
                "t=0",
                "--chamber-by-temperature",
                "--data",
                "bad.csv",
            ],
            "given a temperature weight of 0",
        ),
    ] {
        let mut a = args.clone();
        a.extend(["--out", "o"]);
        let (ok, _, err) = run(&a, &d);
        assert!(!ok && err.contains(want), "{args:?}: {err}");
        assert!(!d.join("o").exists(), "{args:?} wrote a result");
    }
    // the reversible heat: not with the measured surface as input, nor on a cell with an
    // entropic change of its own (named before any data is read)
    let (ok, _, err) = run(
        &[
            "fit",
            "--params",
            "entropic",
            "--surface",
            "measured",
            "--data",
            "bad.csv",
            "--out",
            "o",
        ],
        &d,
    );
    assert!(!ok && err.contains("reversible heat"), "{err}");
    let (ok, _, err) = run(&["export-cell", "--out", "own.toml"], &d);
    assert!(ok, "{err}");
    let mut own = std::fs::read_to_string(d.join("own.toml")).unwrap();
    own.push_str("\n[positive.entropic_change]\nreference_temperature_k = 298.15\n\n[positive.entropic_change.dudt_v_per_k]\nkind = \"polynomial\"\nvariable = \"stoichiometry\"\ncoefficients = [1e-4]\n");
    std::fs::write(d.join("own.toml"), own).unwrap();
    let (ok, _, err) = run(
        &[
            "fit",
            "--cell",
            "own.toml",
            "--params",
            "r_in,entropic_high",
            "--data",
            "nowhere",
            "--out",
            "o",
        ],
        &d,
    );
    assert!(
        !ok && err.contains("--params")
            && err.contains("entropic_change")
            && !err.contains("nowhere"),
        "{err}"
    );
    assert!(!d.join("o").exists());
    let refdir = fastcharge::reference::reference_dir(std::path::Path::new(&format!(
        "{}/../../../shared/reference",
        env!("CARGO_MANIFEST_DIR")
    )))
    .join("vtc5a-measured");
    if !refdir.is_dir() {
        eprintln!(
            "NOTICE: {} not found: the fit run is skipped",
            refdir.display()
        );
        return;
    }
    let data = refdir.display().to_string();
    let (ok, out, err) = run(
        &[
            "fit",
            "--data",
            &data,
            "--train-every",
            "8",
            "--grid",
            "paper",
            "--out",
            "f",
        ],
        &d,
    );
    assert!(ok, "{err}");
    assert!(out.contains("Held-out charges"), "{out}");
    for f in [
        "fitted.toml",
        "report.md",
        "report.json",
        "fig_fit_surface_temperature.png",
    ] {
        assert!(d.join("f").join(f).exists(), "{f}");
    }
    // the reversible heat: its readings from the slow charges beside the fitted coefficient
    // (and the hysteresis' slope, the voltage's own move with temperature)
    let slow = ["US18650VTC5A_1C_0deg.csv", "US18650VTC5A_1C_20deg.csv"]
        .map(|f| refdir.join(f).display().to_string())
        .join(",");
    let (ok, _, err) = run(
        &[
            "fit",
            "--data",
            &slow,
            "--params",
            "entropic,hysteresis",
            "--train-every",
            "1",
            "--grid",
            "paper",
            "--max-evaluations",
            "10",
            "--out",
            "e",
        ],
        &d,
    );
    assert!(ok, "{err}");
    assert!(d.join("e/fig_fit_entropic.png").exists());
    let md = std::fs::read_to_string(d.join("e/report.md")).unwrap();
    assert!(md.contains("read from the slow charges"), "{md}");
    // the hysteresis beside it: explained in the report, written into the cell
    assert!(
        md.contains("`hysteresis_ref` (V) and `hysteresis_slope` (mV/K), where fitted, are added")
            && md.contains("The fitted cell's: H_ref ")
            && md.contains(" mV at 293.15 K, ∂H/∂T "),
        "{md}"
    );
    let cell = std::fs::read_to_string(d.join("e/fitted.toml")).unwrap();
    assert!(cell.contains("[hysteresis]\ncharge_v = "), "{cell}");
    // the slope alone on a cell without a hysteresis is refused before the data are read
    let (ok, _, err) = run(
        &[
            "fit",
            "--data",
            "nowhere",
            "--params",
            "hysteresis_slope",
            "--out",
            "h",
        ],
        &d,
    );
    assert!(
        !ok && err.contains("--params: value hysteresis_slope") && err.contains("hysteresis_ref"),
        "{err}"
    );
    assert!(!d.join("h").exists());
    for case in [
        "US18650VTC5A_1C_0deg |",
        "US18650VTC5A_1C_20deg |",
        "fitted (at the bin's centre)",
    ] {
        assert!(md.contains(case), "{case}: {md}");
    }
    let (ok, _, err) = run(
        &[
            "simulate",
            "--cell",
            "f/fitted.toml",
            "--current",
            "6",
            "--until-soc",
            "0.3",
            "--out",
            "s",
        ],
        &d,
    );
    assert!(ok, "{err}");
}

/// Issue 12 item 2: experiment strings on the command line; bad words named with their
/// position, nothing written.
#[test]
fn experiments_run_from_the_command_line() {
    let d = tmp("experiment");
    let (ok, out, err) = run(
        &[
            "simulate",
            "--grid",
            "paper",
            "--soc-start",
            "0.5",
            "--experiment",
            "Charge at 6 A until 4.2 V",
            "--experiment",
            "Rest for 2 minutes (10 second period)",
            "--repeat",
            "2",
            "--out",
            "e",
        ],
        &d,
    );
    assert!(ok, "{err}");
    assert!(out.contains("4 steps"), "{out}");
    let steps = std::fs::read_to_string(d.join("e/steps.csv")).unwrap();
    assert_eq!(steps.lines().count(), 5, "{steps}");
    assert!(
        steps.contains("voltage limit reached") && steps.contains("duration reached"),
        "{steps}"
    );
    for f in ["timeseries.csv", "summary.json", "plot.png"] {
        assert!(d.join("e").join(f).exists(), "{f}");
    }
    let (ok, _, err) = run(
        &[
            "simulate",
            "--experiment",
            "Charge at 6 A untl 4.2 V",
            "--out",
            "b",
        ],
        &d,
    );
    assert!(
        !ok && err.contains("position 15") && err.contains("untl"),
        "{err}"
    );
    assert!(!d.join("b").exists());
    let (ok, _, err) = run(
        &[
            "simulate",
            "--experiment",
            "Rest for 1 minute",
            "--current",
            "1",
            "--out",
            "b",
        ],
        &d,
    );
    assert!(!ok && err.contains("--current"), "{err}");
}

/// Issue 12 item 4: `--format bdf` and `--format bdf-parquet` write the same table with the
/// Battery Data Format's labels; read back, the Parquet file equals the CSV and both equal
/// fastcharge's own columns where they overlap.
#[test]
fn bdf_csv_and_parquet_round_trip() {
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    let d = tmp("bdf");
    let args = |f: &'static str, out: &'static str| {
        vec![
            "simulate",
            "--grid",
            "paper",
            "--soc-start",
            "0.2",
            "--experiment",
            "Charge at 6 A until 4.1 V",
            "--experiment",
            "Rest for 2 minutes",
            "--format",
            f,
            "--out",
            out,
        ]
    };
    for (f, o) in [("fastcharge", "a"), ("bdf", "b"), ("bdf-parquet", "c")] {
        let (ok, _, err) = run(&args(f, o), &d);
        assert!(ok, "{f}: {err}");
    }
    let read_csv = |p: &str| -> (Vec<String>, Vec<Vec<f64>>) {
        let mut r = csv::Reader::from_path(d.join(p)).unwrap();
        let h: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
        let mut cols = vec![vec![]; h.len()];
        for rec in r.records() {
            for (k, v) in rec.unwrap().iter().enumerate() {
                cols[k].push(v.parse::<f64>().unwrap());
            }
        }
        (h, cols)
    };
    let (ha, a) = read_csv("a/timeseries.csv");
    let (hb, b) = read_csv("b/timeseries.csv");
    assert_eq!(&hb[..3], ["Test Time / s", "Current / A", "Voltage / V"]);
    assert!(
        hb.contains(&"Step Count / 1".to_string()) && hb.contains(&"Net Capacity / Ah".to_string())
    );
    let col = |h: &[String], c: &[Vec<f64>], name: &str| {
        c[h.iter().position(|x| x == name).unwrap()].clone()
    };
    // fastcharge's CSV rounds to the column's decimals (µV, mK), BDF's writes every digit
    let close = |x: &[f64], y: &[f64], tol: f64| {
        x.len() == y.len() && x.iter().zip(y).all(|(p, q)| (p - q).abs() <= tol)
    };
    assert!(close(
        &col(&ha, &a, "voltage_v"),
        &col(&hb, &b, "Voltage / V"),
        5e-7
    ));
    assert!(close(
        &col(&ha, &a, "core_temperature_k"),
        &col(&hb, &b, "core_temperature_k"),
        5e-4
    ));
    let ts: Vec<f64> = col(&ha, &a, "surface_temperature_k")
        .iter()
        .map(|k| k - 273.15)
        .collect();
    assert!(close(
        &ts,
        &col(&hb, &b, "Surface Temperature / degC"),
        5e-4
    ));
    // the net charge is the SOC's change times the capacity (the model's own coulomb count)
    let q = *col(&hb, &b, "Net Capacity / Ah").last().unwrap();
    let soc = col(&ha, &a, "soc");
    assert!(
        (q - (soc.last().unwrap() - soc[0]) * 2.5).abs() < 0.01 * q,
        "{q}"
    );
    // the Parquet file holds the same labels and numbers
    let file = std::fs::File::open(d.join("c/timeseries.parquet")).unwrap();
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .unwrap()
        .build()
        .unwrap();
    let mut pq: Vec<Vec<f64>> = vec![vec![]; hb.len()];
    let mut names = vec![];
    for batch in reader {
        let batch = batch.unwrap();
        names = batch
            .schema()
            .fields()
            .iter()
            .map(|f| f.name().clone())
            .collect();
        for (k, c) in batch.columns().iter().enumerate() {
            let v = c
                .as_any()
                .downcast_ref::<arrow_array::Float64Array>()
                .unwrap();
            pq[k].extend(v.values().iter());
        }
    }
    assert_eq!(names, hb);
    assert!(pq == b, "the Parquet numbers differ from the CSV's");
}

/// Issue 12 item 3: `paper --write-scenarios` writes the study's scenario file; `run` runs a
/// file whose cell is a TOML beside it; bad files are named.
#[test]
fn scenario_files_from_the_command_line() {
    let d = tmp("scenarios");
    let (ok, _, err) = run(&["paper", "--write-scenarios", "sc"], &d);
    assert!(ok, "{err}");
    let text = std::fs::read_to_string(d.join("sc/paper.toml")).unwrap();
    assert_eq!(text, fastcharge::paper::BUILTIN_SCENARIOS);
    let (ok, _, err) = run(&["export-cell", "--out", "sc/cell.toml"], &d);
    assert!(ok, "{err}");
    std::fs::write(
        d.join("sc/mine.toml"),
        "cell = \"cell.toml\"\ngrid = \"paper\"\n[[scenario]]\nscenario = \"warm\"\nambient_c = 30.0\nsoc_target = 0.3\n[scenario.controller]\ntype = \"cccv\"\ncurrent_a = 8.0\nr_out_k_per_w = 4.2\n",
    )
    .unwrap();
    let (ok, out, err) = run(&["run", "sc/mine.toml", "--out", "r"], &d);
    assert!(ok, "{err}");
    assert!(out.contains("warm"), "{out}");
    for f in [
        "summary.md",
        "summary.csv",
        "runs/warm_CCCV-8A.csv",
        "fig_runs.png",
    ] {
        assert!(d.join("r").join(f).exists(), "{f}");
    }
    std::fs::write(d.join("sc/bad.toml"), "[[scenario]]\nscenario = \"x\"\nambient_c = 20.0\n[scenario.controller]\ntype = \"mpc\"\nbta = 3\n").unwrap();
    let (ok, _, err) = run(&["run", "sc/bad.toml", "--out", "b"], &d);
    assert!(
        !ok && err.contains("bad.toml") && err.contains("bta") && err.contains("line 4"),
        "{err}"
    );
    assert!(!d.join("b").exists());
    let (ok, _, err) = run(&["run", "sc/none.toml", "--out", "b"], &d);
    assert!(!ok && err.contains("none.toml"), "{err}");
}

/// Issue 12 item 1: a set written as BPX and read back with --cell bpx:FILE runs as the set
/// itself; JSON without its prefix, unknown formats and bad files are refused by name.
#[test]
fn cells_round_trip_through_bpx_files() {
    let d = tmp("bpx");
    let (ok, _, err) = run(&["export-cell", "--out", "vtc5a.bpx.json"], &d);
    assert!(ok, "{err}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(d.join("vtc5a.bpx.json")).unwrap()).unwrap();
    assert_eq!(v["Header"]["BPX"], "1.1.0");
    assert!(v["Parameterisation"]["Negative electrode"]["OCP [V]"]
        .as_str()
        .unwrap()
        .contains("tanh"));
    let sim = |cell: &str, out: &str| {
        run(
            &[
                "simulate",
                "--cell",
                cell,
                "--grid",
                "paper",
                "--current",
                "10",
                "--soc-start",
                "0.1",
                "--until-soc",
                "0.6",
                "--out",
                out,
            ],
            &d,
        )
    };
    let (ok, _, err) = sim("vtc5a", "a");
    assert!(ok, "{err}");
    let (ok, _, err) = sim("bpx:vtc5a.bpx.json", "b");
    assert!(ok, "{err}");
    let (a, b) = (summary_of(&d, "a"), summary_of(&d, "b"));
    for k in [
        "charge_time_s",
        "max_core_temperature_k",
        "min_anode_potential_v",
    ] {
        let (x, y) = (
            a["summary"][k].as_f64().unwrap(),
            b["summary"][k].as_f64().unwrap(),
        );
        assert!((x - y).abs() <= 1e-6 * x.abs(), "{k}: {x} vs {y}");
    }
    // and to TOML from the BPX file
    let (ok, _, err) = run(
        &[
            "export-cell",
            "--cell",
            "bpx:vtc5a.bpx.json",
            "--format",
            "toml",
            "--out",
            "back.toml",
        ],
        &d,
    );
    assert!(ok, "{err}");
    assert!(std::fs::read_to_string(d.join("back.toml"))
        .unwrap()
        .contains("kind = \"expression\""));
    let (ok, _, err) = sim("vtc5a.bpx.json", "c");
    assert!(!ok && err.contains("bpx:vtc5a.bpx.json"), "{err}");
    let (ok, _, err) = run(&["export-cell", "--format", "xml", "--out", "x"], &d);
    assert!(
        !ok && err.contains("--format") && err.contains("xml"),
        "{err}"
    );
    std::fs::write(
        d.join("bad.json"),
        std::fs::read_to_string(d.join("vtc5a.bpx.json"))
            .unwrap()
            .replace("\"Porosity\"", "\"Porosty\""),
    )
    .unwrap();
    let (ok, _, err) = sim("bpx:bad.json", "e");
    assert!(
        !ok && err.contains("Porosty") && err.contains("not a field"),
        "{err}"
    );
    assert!(!d.join("e").exists());
}

/// Found by a hostile probe: a cell the model cannot follow through a charge (here its core
/// passes 450 K within seconds: R_in ×100, heat capacities ÷50) makes `validate` write stopped
/// cases with their reasons, not abort, and the two-node run that compared nothing leaves its
/// errors empty instead of a perfect-looking 0.
#[test]
fn validate_reports_a_cell_the_model_cannot_follow() {
    let refdir = fastcharge::reference::reference_dir(std::path::Path::new(&format!(
        "{}/../../../shared/reference",
        env!("CARGO_MANIFEST_DIR")
    )))
    .join("vtc5a-measured");
    let case = "US18650VTC5A_6C_0deg.csv";
    if !refdir.join(case).is_file() {
        eprintln!("NOTICE: {} not found: test skipped", refdir.display());
        return;
    }
    let d = tmp("validate-stops");
    std::fs::create_dir_all(d.join("ref/vtc5a-measured")).unwrap();
    std::fs::copy(refdir.join(case), d.join("ref/vtc5a-measured").join(case)).unwrap();
    let (ok, _, err) = run(&["export-cell", "--out", "cell.toml"], &d);
    assert!(ok, "{err}");
    let text = std::fs::read_to_string(d.join("cell.toml")).unwrap();
    let scaled = |line: &str, by: f64| {
        let (k, v) = line.split_once(" = ").unwrap();
        format!("{k} = {}", v.trim().parse::<f64>().unwrap() * by)
    };
    let bad: Vec<String> = text
        .lines()
        .map(|l| match l.split(' ').next() {
            Some("r_in_k_per_w") => scaled(l, 100.0),
            Some(
                "core_heat_capacity_j_per_k"
                | "surface_heat_capacity_j_per_k"
                | "whole_cell_heat_capacity_j_per_k",
            ) => scaled(l, 0.02),
            _ => l.to_string(),
        })
        .collect();
    std::fs::write(d.join("bad.toml"), bad.join("\n")).unwrap();
    let (ok, _, err) = run(
        &[
            "validate",
            "--reference",
            "ref",
            "--cell",
            "bad.toml",
            "--out",
            "v",
        ],
        &d,
    );
    assert!(ok, "{err}");
    let md = std::fs::read_to_string(d.join("v/validation.md")).unwrap();
    assert!(
        md.contains("stopped at") && md.contains("Why each stopped"),
        "{md}"
    );
    assert!(md.contains("outside the model's range"), "{md}");
    let csv = std::fs::read_to_string(d.join("v/validation.csv")).unwrap();
    let mut rows = csv.lines();
    let header: Vec<&str> = rows.next().unwrap().split(',').collect();
    let row = rows.next().unwrap();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    // the quoted reasons hold no comma: split on the commas before them
    let fields: Vec<&str> = row.splitn(header.len(), ',').collect();
    assert!(
        !fields[col("default_grid_stopped_at_s")].is_empty(),
        "{row}"
    );
    assert!(
        fields[col("two_node_surface_temperature_rmse_K")].is_empty(),
        "{row}"
    );
    assert!(row.contains("temperature"), "{row}");
    assert!(!csv.contains("NaN"), "{csv}");
}
