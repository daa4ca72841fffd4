//! `hil montecarlo` as a user runs it: a small campaign through CAN
//! frames; the same campaign in two shards (one as a Kubernetes Indexed
//! Job, one as a Slurm array task) merged gives exactly the unsharded
//! result; an interrupted campaign (its runs.jsonl cut mid-line) resumes to
//! the same bytes; bad campaign files are refused with the field named.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Three cases × 4 runs, every kind of random variable, a short loiter.
const CAMPAIGN: &str = r#"
name = "ci"
description = "A small campaign for the tests."
seed = 11
runs = 4
loiter_seconds = 5
exchange = "frames"

[draws]
wind_speed = { uniform = [0.0, 4.0] }
wind_from = { uniform = [0.0, 360.0] }
turbulence = { choice = ["none", "light"] }
stuck_angle = { symmetric = [5.0, 15.0] }
fault_onset = { uniform = [0.0, 20.0] }
mass = { normal = [1.0, 0.03] }
servo_lag = { uniform = [0.8, 1.3] }

[[case]]
alpha_d = [1.0, 0.5]
adaptive = [false, true]

[[case]]
fault = "left_aileron:stuck"
adaptive = true

[[claim]]
case = "a0.50-adaptive"
metric = "completed"
min = 0.5
"#;

/// Runs `c` with no scheduler variables of the test's own environment,
/// only `env`'s (a CI runner inside Kubernetes or Slurm must not leak its
/// shard into the tests).
fn run_clean<V: AsRef<std::ffi::OsStr>>(mut c: Command, env: &[(&str, V)]) -> Output {
    for k in [
        "JOB_COMPLETION_INDEX",
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_MIN",
        "SLURM_ARRAY_TASK_MAX",
        "SLURM_ARRAY_JOB_ID",
        "SHARDS",
    ] {
        c.env_remove(k);
    }
    for (k, v) in env {
        c.env(k, v);
    }
    match c.output() {
        Ok(o) => o,
        Err(e) => panic!("running {:?}: {e}", c.get_program()),
    }
}

fn hil(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_hil"));
    c.args(args);
    run_clean(c, env)
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "hil failed: {}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hil-mc-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn campaign_file(dir: &Path, text: &str) -> String {
    let _ = std::fs::create_dir_all(dir);
    let p = dir.join("campaign-in.toml");
    if let Err(e) = std::fs::write(&p, text) {
        panic!("{}: {e}", p.display());
    }
    p.to_string_lossy().into_owned()
}

fn fly(campaign: &str, out: &Path, extra: &[&str], env: &[(&str, &str)]) {
    let o = out.to_string_lossy();
    let mut args = vec!["montecarlo", "--campaign", campaign, "--out", &o];
    args.extend_from_slice(extra);
    ok(&hil(&args, env));
}

#[test]
fn a_campaign_writes_every_run_and_its_summary() {
    let root = tmp("whole");
    let c = campaign_file(&root, CAMPAIGN);
    let out = root.join("all");
    fly(&c, &out, &["--jobs", "2"], &[]);
    let runs: Vec<serde_json::Value> = read(&out.join("runs.jsonl"))
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert_eq!(runs.len(), 5 * 4);
    // Paired: run i of every case flew the same draws, apart from the case's own.
    for r in &runs {
        let twin = &runs[r["index"].as_u64().unwrap_or(0) as usize];
        assert_eq!(r["draws"]["seed"], twin["draws"]["seed"], "{r}");
        assert_eq!(r["draws"]["mass"], twin["draws"]["mass"]);
        if r["case"] == "a1.00-nominal" {
            assert_eq!(
                r["J_traj_norm"], 1.0,
                "the healthy nominal is its own reference: {r}"
            );
        }
        for k in [
            "completed",
            "crashed",
            "why_ended",
            "J_traj",
            "J_phi_norm",
            "rate_ratio_max",
        ] {
            assert!(r.get(k).is_some(), "{k} missing in {r}");
        }
    }
    let stuck: Vec<f64> = runs
        .iter()
        .filter(|r| r["fault"].as_str().is_some_and(|f| f.contains("stuck")))
        .filter_map(|r| r["draws"]["stuck_angle"].as_f64())
        .collect();
    assert!(
        stuck.iter().all(|a| (5.0..=15.0).contains(&a.abs())),
        "{stuck:?}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&read(&out.join("summary.json"))).unwrap_or_default();
    assert_eq!(summary["runs"], 20);
    let case = &summary["cases"][3];
    assert_eq!(case["case"], "a0.50-adaptive");
    assert!(case["metrics"]["J_traj_norm"]["p90"].is_number(), "{case}");
    let report = read(&out.join("report.md"));
    assert!(report.contains("## Claims") && report.contains("dist_J_traj_norm.png"));
    assert!(out.join("dist_J_traj_norm.png").is_file());
}

#[test]
fn shards_merged_equal_the_unsharded_campaign_and_a_cut_campaign_resumes() {
    let root = tmp("shards");
    let c = campaign_file(&root, CAMPAIGN);
    let all = root.join("all");
    fly(&c, &all, &["--jobs", "2"], &[]);
    // Shard 0 as a Kubernetes Indexed Job, shard 1 as a Slurm array task.
    let s0 = root.join("shard-0");
    let s1 = root.join("shard-1");
    fly(
        &c,
        &s0,
        &["--jobs", "1", "--shard", "auto", "--shards", "2"],
        &[("JOB_COMPLETION_INDEX", "0")],
    );
    fly(
        &c,
        &s1,
        &["--jobs", "1", "--shard", "auto"],
        &[
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_MAX", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "2"),
        ],
    );
    assert_eq!(read(&s0.join("runs.jsonl")).lines().count(), 10);
    let merged = root.join("merged");
    let (a, b, m) = (
        s0.to_string_lossy(),
        s1.to_string_lossy(),
        merged.to_string_lossy(),
    );
    ok(&hil(&["montecarlo", "merge", &a, &b, "--out", &m], &[]));
    for f in ["runs.jsonl", "summary.json"] {
        assert!(
            read(&all.join(f)) == read(&merged.join(f)),
            "{f} of the merged shards differs from the unsharded campaign"
        );
    }
    // Interrupted: 7 runs kept and half of the 8th (a process killed mid-write).
    let text = read(&all.join("runs.jsonl"));
    let lines: Vec<&str> = text.lines().collect();
    let cut = format!("{}\n{}", lines[..7].join("\n"), &lines[7][..40]);
    let resumed = root.join("resumed");
    let _ = std::fs::create_dir_all(&resumed);
    for (f, t) in [
        ("runs.jsonl", cut.as_str()),
        ("campaign.toml", &read(&all.join("campaign.toml"))),
        ("shard.json", &read(&all.join("shard.json"))),
    ] {
        if let Err(e) = std::fs::write(resumed.join(f), t) {
            panic!("{e}");
        }
    }
    let r = resumed.to_string_lossy();
    let o = hil(&["montecarlo", "--campaign", &c, "--out", &r], &[]);
    ok(&o);
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("7 already in runs.jsonl"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for f in ["runs.jsonl", "summary.json"] {
        assert!(
            read(&all.join(f)) == read(&resumed.join(f)),
            "{f} of the resumed campaign differs"
        );
    }
    // Another campaign in the same directory is refused, nothing touched.
    let other = campaign_file(
        &root.join("other"),
        &CAMPAIGN.replace("seed = 11", "seed = 12"),
    );
    let o = hil(&["montecarlo", "--campaign", &other, "--out", &r], &[]);
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("another campaign"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(read(&all.join("runs.jsonl")) == read(&resumed.join("runs.jsonl")));
}

#[test]
fn bad_campaigns_and_shards_are_refused_with_the_field_named() {
    let root = tmp("bad");
    for (edit, needle) in [
        (("runs = 4", "runs = -1"), "runs"),
        (
            ("{ normal = [1.0, 0.03] }", "{ normal = [1.0, 0.3] }"),
            "draws.mass",
        ),
        (
            (
                "servo_lag = { uniform = [0.8, 1.3] }",
                "servo_lag = { uniform = [0.8, 12.0] }",
            ),
            "draws.servo_lag",
        ),
        (
            ("\"left_aileron:stuck\"", "\"left_aileron:stuk\""),
            "case[1].fault[0]",
        ),
        (
            ("metric = \"completed\"", "metric = \"J\""),
            "claim[0].metric",
        ),
        (
            (
                "turbulence = { choice = [\"none\", \"light\"] }",
                "turbulence = \"severe\"",
            ),
            "draws.turbulence",
        ),
    ] {
        let c = campaign_file(&root, &CAMPAIGN.replace(edit.0, edit.1));
        let o = hil(
            &[
                "montecarlo",
                "--campaign",
                &c,
                "--out",
                &root.join("o").to_string_lossy(),
            ],
            &[],
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(needle),
            "{edit:?}: {err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
    let c = campaign_file(&root, CAMPAIGN);
    for (shard, env, needle) in [
        ("2/2", vec![], "--shard"),
        ("auto", vec![], "neither a Kubernetes"),
        ("auto", vec![("JOB_COMPLETION_INDEX", "1")], "--shards N"),
        (
            "auto",
            vec![
                ("SLURM_ARRAY_TASK_ID", "5"),
                ("SLURM_ARRAY_TASK_COUNT", "2"),
            ],
            "not a shard of 2",
        ),
    ] {
        let o = hil(
            &[
                "montecarlo",
                "--campaign",
                &c,
                "--out",
                &root.join("s").to_string_lossy(),
                "--shard",
                shard,
            ],
            &env,
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(needle),
            "{shard} {env:?}: {err}"
        );
    }
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_default()
}

/// PyYAML reads the Kubernetes manifests (installed by test.sh).
fn python() -> PathBuf {
    let p = std::env::var_os("HIL_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace().join("target/pyenv/bin/python"));
    assert!(
        p.exists(),
        "PyYAML is needed: {} does not exist. Run ./test.sh, or set HIL_PYTHON to a Python with `yaml` installed",
        p.display()
    );
    p
}

fn sh(script: &str, env: &[(&str, String)]) {
    let mut c = Command::new("sh");
    c.arg("-c").arg(script);
    ok(&run_clean(c, env));
}

fn same_as(all: &Path, merged: &Path, how: &str) {
    for f in ["runs.jsonl", "summary.json"] {
        assert!(
            read(&all.join(f)) == read(&merged.join(f)),
            "{f} flown as {how} differs from the unsharded campaign"
        );
    }
}

/// deploy/montecarlo-job.yaml's container command, run once per index as
/// the Indexed Job's pods would, then the merge Job's; and
/// deploy/montecarlo.sbatch run once per array task as Slurm would: both
/// give exactly the unsharded campaign.
#[test]
fn the_kubernetes_job_and_the_slurm_array_fly_the_campaign_as_one_machine_does() {
    let root = tmp("deploy");
    let c = campaign_file(&root, CAMPAIGN);
    let all = root.join("all");
    fly(&c, &all, &["--jobs", "2"], &[]);
    let deploy = workspace().join("deploy");
    let o = match Command::new(python())
        .arg(workspace().join("tests/interop/k8s_job.py"))
        .arg(deploy.join("montecarlo-job.yaml"))
        .arg(deploy.join("montecarlo-merge.yaml"))
        .output()
    {
        Ok(o) => o,
        Err(e) => panic!("python: {e}"),
    };
    ok(&o);
    let job: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or_default();
    let bin = env!("CARGO_BIN_EXE_hil");
    let k8s = root.join("k8s");
    let local = |cmd: &str| {
        cmd.replacen("exec hil ", &format!("exec {bin} "), 1)
            .replace("/campaigns/robustness.toml", &c)
            .replace(
                job["results"].as_str().unwrap_or("/results"),
                &k8s.to_string_lossy(),
            )
    };
    let n = job["completions"].as_u64().unwrap_or(0);
    assert!(n > 1, "{job}");
    for i in 0..n {
        sh(
            &local(job["command"].as_str().unwrap_or("")),
            &[("JOB_COMPLETION_INDEX", i.to_string())],
        );
    }
    sh(&local(job["merge"].as_str().unwrap_or("")), &[]);
    same_as(&all, &k8s.join("merged"), "a Kubernetes Indexed Job");

    let sbatch = deploy.join("montecarlo.sbatch");
    let text = read(&sbatch);
    let tasks: u64 = text
        .lines()
        .find_map(|l| l.strip_prefix("#SBATCH --array=0-"))
        .and_then(|n| n.trim().parse().ok())
        .map(|last: u64| last + 1)
        .unwrap_or_else(|| panic!("no #SBATCH --array=0-N in {}", sbatch.display()));
    let slurm = root.join("slurm");
    for i in 0..tasks {
        let env = [
            ("HIL", bin.to_string()),
            ("CAMPAIGN", c.clone()),
            ("RESULTS", slurm.to_string_lossy().into_owned()),
            ("SLURM_ARRAY_TASK_ID", i.to_string()),
            ("SLURM_ARRAY_TASK_COUNT", tasks.to_string()),
            ("SLURM_ARRAY_TASK_MIN", "0".into()),
            ("SLURM_CPUS_PER_TASK", "1".into()),
        ];
        sh(&format!("bash {}", sbatch.display()), &env);
    }
    let s = slurm.to_string_lossy();
    sh(
        &format!("{bin} montecarlo merge {s}/shard-* --out {s}/merged"),
        &[],
    );
    same_as(&all, &slurm.join("merged"), "a Slurm array");
}

/// A directory that holds something else is refused before anything in
/// it is touched: other parameters (by content), a non-campaign
/// directory, a merge into one of its shards. An edited description is
/// taken over.
#[test]
fn a_directory_is_resumed_only_by_the_same_flights() {
    let root = tmp("guard");
    let c = campaign_file(&root, &CAMPAIGN.replace("runs = 4", "runs = 2"));
    let done = root.join("done");
    fly(&c, &done, &["--jobs", "2"], &[]);
    let report = read(&done.join("report.md"));
    let params = root.join("params.toml");
    let _ = std::fs::write(&params, "[attitude]\nroll_tc = 0.5\n");
    let d = done.to_string_lossy();
    let o = hil(
        &[
            "montecarlo",
            "--campaign",
            &c,
            "--out",
            &d,
            "--params",
            &params.to_string_lossy(),
        ],
        &[],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("another airframe, mission or parameters"),
        "{err}"
    );
    assert!(
        read(&done.join("report.md")) == report,
        "a refused resume touched report.md"
    );
    // The same parameters in a file: the same flights.
    let _ = std::fs::write(&params, "[attitude]\nroll_tc = 0.4\n");
    let o = hil(
        &[
            "montecarlo",
            "--campaign",
            &c,
            "--out",
            &d,
            "--params",
            &params.to_string_lossy(),
        ],
        &[],
    );
    ok(&o);
    assert!(String::from_utf8_lossy(&o.stderr).contains("nothing left to fly"));
    // A new description is not another campaign.
    let c2 = campaign_file(
        &root.join("c2"),
        &read(Path::new(&c)).replace("A small campaign", "Another text"),
    );
    ok(&hil(&["montecarlo", "--campaign", &c2, "--out", &d], &[]));
    assert!(read(&done.join("campaign.toml")).contains("Another text"));
    let stray = root.join("stray");
    let _ = std::fs::create_dir_all(&stray);
    let _ = std::fs::write(stray.join("notes.md"), "mine");
    let o = hil(
        &[
            "montecarlo",
            "--campaign",
            &c,
            "--out",
            &stray.to_string_lossy(),
        ],
        &[],
    );
    assert!(
        !o.status.success()
            && String::from_utf8_lossy(&o.stderr).contains("not a campaign directory")
    );
    assert_eq!(read(&stray.join("notes.md")), "mine");
    let o = hil(&["montecarlo", "merge", &d, "--out", &d], &[]);
    assert!(
        !o.status.success()
            && String::from_utf8_lossy(&o.stderr).contains("merge into a new directory")
    );
}

/// The shard count of a Slurm task comes from what a partial resubmission
/// does not change: a partial array with no results refuses to guess; the
/// same task beside the first submission's shards takes their count. A
/// merge with shards missing fails with status 3 unless asked to accept it;
/// outside Slurm the sbatch script flies the whole campaign.
#[test]
fn a_partial_slurm_array_takes_the_shard_count_from_the_results_and_an_incomplete_merge_fails() {
    let root = tmp("partial");
    let c = campaign_file(&root, CAMPAIGN);
    let results = root.join("results");
    let task = |id: &str, count: &str, min: &str, max: &str| {
        let out = results.join(format!("shard-{id}"));
        let o = out.to_string_lossy().into_owned();
        hil(
            &[
                "montecarlo",
                "--campaign",
                &c,
                "--shard",
                "auto",
                "--out",
                &o,
            ],
            &[
                ("SLURM_ARRAY_TASK_ID", id),
                ("SLURM_ARRAY_TASK_COUNT", count),
                ("SLURM_ARRAY_TASK_MIN", min),
                ("SLURM_ARRAY_TASK_MAX", max),
            ],
        )
    };
    // `sbatch --array=1,3` into a new directory: refused, nothing guessed
    let o = task("1", "2", "1", "3");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("not the whole array") && err.contains("--shards"),
        "{err}"
    );
    assert!(!results.join("shard-1").join("runs.jsonl").exists());
    // the first submission (0-3) flew shards 0 and 2 only
    ok(&task("0", "4", "0", "3"));
    ok(&task("2", "4", "0", "3"));
    let r = results.to_string_lossy();
    let (s0, s2) = (format!("{r}/shard-0"), format!("{r}/shard-2"));
    let m = root.join("merged").to_string_lossy().into_owned();
    let o = hil(&["montecarlo", "merge", &s0, &s2, "--out", &m], &[]);
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("incomplete"));
    ok(&hil(
        &[
            "montecarlo",
            "merge",
            &s0,
            &s2,
            "--out",
            &m,
            "--allow-incomplete",
        ],
        &[],
    ));
    // `sbatch --array=1,3` into the same results: shards 1/4 and 3/4
    ok(&task("1", "2", "1", "3"));
    ok(&task("3", "2", "1", "3"));
    let shard: serde_json::Value =
        serde_json::from_str(&read(&results.join("shard-3").join("shard.json")))
            .unwrap_or_default();
    assert_eq!(
        (shard["index"].as_u64(), shard["count"].as_u64()),
        (Some(3), Some(4))
    );
    sh(
        &format!(
            "{} montecarlo merge {r}/shard-* --out {}",
            env!("CARGO_BIN_EXE_hil"),
            root.join("whole").display()
        ),
        &[],
    );
    // outside Slurm, the sbatch script flies the whole campaign as one shard
    let local = root.join("local");
    sh(
        &format!(
            "bash {}",
            workspace().join("deploy/montecarlo.sbatch").display()
        ),
        &[
            ("HIL", env!("CARGO_BIN_EXE_hil").to_string()),
            ("CAMPAIGN", c.clone()),
            ("RESULTS", local.to_string_lossy().into_owned()),
            ("SLURM_CPUS_PER_TASK", "2".into()),
        ],
    );
    same_as(
        &local.join("shard-0"),
        &root.join("whole"),
        "the sbatch script outside Slurm",
    );
}

/// A one-node Slurm cluster of this machine's own (tests/slurm/cluster.sh),
/// stopped when dropped.
struct Cluster {
    dir: PathBuf,
    conf: PathBuf,
}

impl Cluster {
    /// `None` (with the exact command to install it printed) where Debian's
    /// Slurm is not installed or the test is not root.
    fn start(dir: &Path) -> Option<Self> {
        let script = workspace().join("tests/slurm/cluster.sh");
        let have = Command::new("sh")
            .arg("-c")
            .arg("command -v slurmctld && command -v slurmd && command -v sbatch && command -v munged")
            .output()
            .is_ok_and(|o| o.status.success());
        let root = Command::new("id")
            .arg("-u")
            .output()
            .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).trim() == "0");
        if !have || !root {
            eprintln!(
                "SKIPPED: a real Slurm needs root and Debian's packages: sudo apt-get install -y slurmctld slurmd slurm-client munge (./test.sh installs them as root)"
            );
            return None;
        }
        let c = Cluster {
            dir: dir.to_path_buf(),
            conf: dir.join("slurm.conf"),
        };
        let mut cmd = Command::new("bash");
        cmd.arg(&script).arg("start").arg(dir);
        ok(&run_clean(cmd, &[] as &[(&str, &str)]));
        Some(c)
    }

    /// A Slurm client command's standard output (it must succeed).
    fn run(&self, program: &str, args: &[&str]) -> String {
        let mut c = Command::new(program);
        c.args(args).current_dir(&self.dir);
        let o = run_clean(c, &[("SLURM_CONF", self.conf.as_os_str())]);
        assert!(
            o.status.success(),
            "{program} {args:?}: {}{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).trim().to_string()
    }

    /// `scontrol show job`'s JobState of every task of `job`.
    fn states(&self, job: &str) -> Vec<String> {
        self.run("scontrol", &["-o", "show", "job", job])
            .lines()
            .filter_map(|l| {
                l.split_whitespace()
                    .find_map(|w| w.strip_prefix("JobState="))
                    .map(str::to_string)
            })
            .collect()
    }

    /// Waits until no task of `job` is pending or running; returns their states.
    fn wait(&self, job: &str, limit: std::time::Duration) -> Vec<String> {
        let t0 = std::time::Instant::now();
        loop {
            let s = self.states(job);
            if !s.is_empty()
                && s.iter().all(|s| {
                    !matches!(
                        s.as_str(),
                        "PENDING" | "RUNNING" | "CONFIGURING" | "COMPLETING" | "REQUEUED"
                    )
                })
            {
                return s;
            }
            assert!(
                t0.elapsed() < limit,
                "job {job} still {s:?} after {limit:?}"
            );
            std::thread::sleep(std::time::Duration::from_millis(200));
        }
    }
}

impl Cluster {
    /// Requeues task 1 of `job` once it has written a run into `runs`, and
    /// releases it at once (Slurm holds a requeued job for two minutes).
    /// Returns the runs it had flown.
    fn requeue_mid_run(&self, job: &str, runs: &Path) -> usize {
        let count = || std::fs::read_to_string(runs).map_or(0, |t| t.lines().count());
        let until = std::time::Instant::now() + std::time::Duration::from_secs(60);
        while count() == 0 {
            assert!(std::time::Instant::now() < until, "task 1 never flew a run");
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        let before = count();
        let task = format!("{job}_1");
        self.run("scontrol", &["requeue", &task]);
        // The hold is set once the task is back in the queue: release it
        // then, until it runs again (its Restarts count says it did).
        let until = std::time::Instant::now() + std::time::Duration::from_secs(30);
        loop {
            let reason = self.run("squeue", &["-h", "-j", &task, "-o", "%T %r"]);
            let restarted = self
                .run("scontrol", &["-o", "show", "job", &task])
                .split_whitespace()
                .any(|w| w.strip_prefix("Restarts=").is_some_and(|n| n != "0"));
            if reason.starts_with("PENDING") && reason.contains("BeginTime") {
                self.run(
                    "scontrol",
                    &["update", &format!("jobid={task}"), "StartTime=now"],
                );
            } else if restarted
                && !reason.starts_with("PENDING")
                && !reason.starts_with("COMPLETING")
            {
                break;
            }
            assert!(
                std::time::Instant::now() < until,
                "requeued task {task} not released: {reason}"
            );
            std::thread::sleep(std::time::Duration::from_millis(200));
        }
        before
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(workspace().join("tests/slurm/cluster.sh"))
            .arg("stop")
            .arg(&self.dir)
            .output();
    }
}

/// A `hil` that fails task 2's first attempt before it flies (a node
/// lost), so that the user resubmits it as a partial array.
fn failing_once_wrapper(root: &Path, bin: &str) -> PathBuf {
    let wrapper = root.join("hil-wrapper");
    let marker = root.join("task2-failed");
    if let Err(e) = std::fs::write(
        &wrapper,
        format!(
            "#!/bin/sh\nif [ \"$SLURM_ARRAY_TASK_ID\" = 2 ] && [ ! -e {m} ]; then touch {m}; echo 'simulated node failure' >&2; exit 1; fi\nexec {bin} \"$@\"\n",
            m = marker.display()
        ),
    ) {
        panic!("{e}");
    }
    use std::os::unix::fs::PermissionsExt as _;
    if let Err(e) = std::fs::set_permissions(&wrapper, std::fs::Permissions::from_mode(0o755)) {
        panic!("{e}");
    }
    wrapper
}

/// deploy/montecarlo.sbatch as Slurm runs it (issue N): a 3-task array on
/// a real one-node cluster, one task requeued mid-run (its log keeps both
/// attempts, the second resumes its shard), one task that fails
/// resubmitted as a partial array into the same results, and the merge
/// submitted with an `afterok` dependency equal to the unsharded campaign.
#[test]
fn the_sbatch_array_on_a_real_slurm_survives_a_requeue_and_a_partial_resubmission() {
    let root = tmp("slurm-real");
    let Some(cluster) = Cluster::start(&root.join("cluster")) else {
        return;
    };
    let t0 = std::time::Instant::now();
    let c = campaign_file(&root, &CAMPAIGN.replace("runs = 4", "runs = 9"));
    let all = root.join("all");
    fly(&c, &all, &["--jobs", "2"], &[]);
    let bin = env!("CARGO_BIN_EXE_hil");
    let wrapper = failing_once_wrapper(&root, bin);
    let results = root.join("results");
    let export = format!(
        "--export=ALL,HIL={},CAMPAIGN={c},RESULTS={}",
        wrapper.display(),
        results.display()
    );
    let sbatch = workspace().join("deploy/montecarlo.sbatch");
    let sbatch = sbatch.to_string_lossy();
    let job = cluster.run(
        "sbatch",
        &[
            "--parsable",
            "--array=0-2",
            "--cpus-per-task=1",
            "--mem=256M",
            &export,
            &sbatch,
        ],
    );
    // requeue task 1 once it has flown some of its runs
    let before = cluster.requeue_mid_run(&job, &results.join("shard-1").join("runs.jsonl"));
    let states = cluster.wait(&job, std::time::Duration::from_secs(90));
    assert_eq!(
        states.iter().filter(|s| *s == "COMPLETED").count(),
        2,
        "{states:?}"
    );
    assert_eq!(
        states.iter().filter(|s| *s == "FAILED").count(),
        1,
        "{states:?}"
    );
    let log1 = read(&cluster.dir.join(format!("hil-montecarlo-{job}_1.log")));
    assert!(
        log1.contains("restart 0") && log1.contains("restart 1"),
        "--open-mode=append keeps both attempts' log:\n{log1}"
    );
    assert!(
        before < 15,
        "task 1 was requeued mid-run ({before} of 15 runs)"
    );
    let second = log1.split("(restart 1)").nth(1).unwrap_or_default();
    assert!(
        second.contains("already in runs.jsonl") && !second.contains("15 to fly"),
        "the requeued attempt resumes its shard:\n{log1}"
    );
    // the partial resubmission of task 2 into the same results, then the merge
    let again = cluster.run(
        "sbatch",
        &[
            "--parsable",
            "--array=2",
            "--cpus-per-task=1",
            "--mem=256M",
            &export,
            &sbatch,
        ],
    );
    let merge_cmd = "\"$HIL\" montecarlo merge \"$RESULTS\"/shard-* --out \"$RESULTS\"/merged";
    let merge = cluster.run(
        "sbatch",
        &[
            "--parsable",
            &format!("--dependency=afterok:{again}"),
            &format!("--export=ALL,HIL={bin},RESULTS={}", results.display()),
            "--output=merge-%j.log",
            "--wrap",
            merge_cmd,
        ],
    );
    let states = cluster.wait(&merge, std::time::Duration::from_secs(90));
    assert_eq!(
        states,
        ["COMPLETED"],
        "{}",
        read(&cluster.dir.join(format!("merge-{merge}.log")))
    );
    assert_eq!(cluster.states(&again), ["COMPLETED"]);
    let shard2: serde_json::Value =
        serde_json::from_str(&read(&results.join("shard-2").join("shard.json")))
            .unwrap_or_default();
    assert_eq!(shard2["count"].as_u64(), Some(3), "{shard2}");
    same_as(
        &all,
        &results.join("merged"),
        "a real Slurm array, requeued and resubmitted",
    );
    println!(
        "real Slurm: array of 3 (one requeued after {before} runs, one resubmitted as --array=2) and the afterok merge in {:.1} s",
        t0.elapsed().as_secs_f64()
    );
}
