//! A campaign's output directory: `campaign.toml` (the campaign flown, to
//! resume and merge against), `shard.json`, `runs.jsonl` (one run per
//! line, appended as runs land, so an interrupted campaign resumes where
//! it stopped), and at the end `summary.json` and `report.md`.

use std::collections::HashMap;
use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use crate::error::GatewayError;
use crate::out::flight_logs::{OutDirLock, prepare_out_dir};
use crate::out::report::{write_atomic, write_json};
use crate::sim::campaign::Campaign;
use crate::sim::montecarlo::{RunRecord, Shard, Summary, summarise};

/// `shard.json`: which part of the campaign a directory holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardFile {
    /// 0-based shard index.
    pub index: usize,
    /// Shards in all.
    pub count: usize,
    /// What else the runs depend on: the profile, mission and autopilot
    /// parameters (a digest), as [`setup_of`] writes it.
    #[serde(default)]
    pub setup: String,
    /// The directories merged into this one, if it was merged.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub merged_from: Vec<String>,
}

fn bad(dir: &Path, file: &str, reason: impl Into<String>) -> GatewayError {
    GatewayError::Campaign {
        file: dir.join(file).display().to_string(),
        field: String::new(),
        reason: reason.into(),
    }
}

/// Reads `runs.jsonl` of `dir` (none: empty). A last line cut short (a
/// process killed mid-write) is dropped and cut from the file; any other
/// bad line is an error with its number. Every run must belong to `c`.
pub fn read_runs(dir: &Path, c: &Campaign, repair: bool) -> Result<Vec<RunRecord>, GatewayError> {
    let path = dir.join("runs.jsonl");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(GatewayError::io(&path, "cannot read it", e)),
    };
    let mut runs = Vec::new();
    let mut good_len = 0;
    let mut seen: HashMap<(String, usize), usize> = HashMap::new();
    let lines: Vec<&str> = text.split_inclusive('\n').collect();
    for (n, line) in lines.iter().enumerate() {
        let last = n + 1 == lines.len();
        match serde_json::from_str::<RunRecord>(line.trim_end()) {
            Ok(r) if line.ends_with('\n') => {
                if !c.cases.iter().any(|k| k.name == r.case) || r.index >= c.runs {
                    return Err(bad(
                        dir,
                        "runs.jsonl",
                        format!(
                            "line {}: run {} of case `{}` is not in campaign `{}`",
                            n + 1,
                            r.index,
                            r.case,
                            c.name
                        ),
                    ));
                }
                if let Some(first) = seen.insert((r.case.clone(), r.index), n + 1) {
                    return Err(bad(
                        dir,
                        "runs.jsonl",
                        format!(
                            "line {}: run {} of `{}` again (first on line {first})",
                            n + 1,
                            r.index,
                            r.case
                        ),
                    ));
                }
                good_len += line.len();
                runs.push(r);
            }
            _ if last => {
                if repair {
                    let f = OpenOptions::new()
                        .write(true)
                        .open(&path)
                        .map_err(|e| GatewayError::io(&path, "cannot open it", e))?;
                    f.set_len(good_len as u64)
                        .map_err(|e| GatewayError::io(&path, "cannot cut its last line", e))?;
                    eprintln!(
                        "{}: dropped a last line cut short (line {}); that run is flown again",
                        path.display(),
                        n + 1
                    );
                }
            }
            Err(e) => return Err(bad(dir, "runs.jsonl", format!("line {}: {e}", n + 1))),
            Ok(_) => {}
        }
    }
    Ok(runs)
}

/// The profile, mission and parameters the runs are flown with, in one
/// line (the parameters as an FNV-1a digest of their JSON): a directory
/// resumes and shards merge only with the same.
pub fn setup_of(profile: &crate::profile::Profile, params: &controller::AutopilotParams) -> String {
    let json = serde_json::to_string(params).unwrap_or_default();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in json.bytes() {
        h = (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3);
    }
    format!(
        "profile {}; mission {}; parameters {h:016x}",
        profile.file, profile.mission_file
    )
}

fn read_shard(dir: &Path) -> Result<Option<ShardFile>, GatewayError> {
    let p = dir.join("shard.json");
    match std::fs::read_to_string(&p) {
        Ok(t) => serde_json::from_str(&t)
            .map(Some)
            .map_err(|e| bad(dir, "shard.json", e.to_string())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(GatewayError::io(&p, "cannot read it", e)),
    }
}

/// An open campaign directory being flown into.
pub struct CampaignDir {
    dir: PathBuf,
    runs: Mutex<File>,
    _lock: OutDirLock,
}

impl CampaignDir {
    /// Opens (or creates) `dir` for `c`'s `shard`: the campaign and shard
    /// must be those it already holds. Returns the runs already in it.
    pub fn open(
        dir: &Path,
        c: &Campaign,
        shard: Shard,
        setup: &str,
    ) -> Result<(Self, Vec<RunRecord>), GatewayError> {
        let lock = prepare_out_dir(dir)?;
        let toml = dir.join("campaign.toml");
        match std::fs::read_to_string(&toml) {
            Ok(t) if t == c.text => {}
            Ok(_) => {
                return Err(bad(
                    dir,
                    "campaign.toml",
                    format!(
                        "this directory holds another campaign (or another version of {}); resume with that file or choose another --out",
                        c.file
                    ),
                ));
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                write_atomic(&toml, c.text.as_bytes())?
            }
            Err(e) => return Err(GatewayError::io(&toml, "cannot read it", e)),
        }
        match read_shard(dir)? {
            Some(s) if (s.index, s.count) != (shard.index, shard.count) => {
                return Err(bad(
                    dir,
                    "shard.json",
                    format!(
                        "holds shard {}/{}, not {shard}; pass --shard {}/{} to resume it",
                        s.index, s.count, s.index, s.count
                    ),
                ));
            }
            Some(s) if s.setup != setup => {
                return Err(bad(
                    dir,
                    "shard.json",
                    format!(
                        "its runs were flown with {}, not {setup}; resume with the same --profile, --mission and --params",
                        s.setup
                    ),
                ));
            }
            Some(_) => {}
            None => write_json(
                &dir.join("shard.json"),
                &ShardFile {
                    index: shard.index,
                    count: shard.count,
                    setup: setup.to_string(),
                    merged_from: Vec::new(),
                },
            )?,
        }
        let done = read_runs(dir, c, true)?;
        if let Some(r) = done.iter().find(|r| !shard.owns(r.index)) {
            return Err(bad(
                dir,
                "runs.jsonl",
                format!("run {} of `{}` is not shard {shard}'s", r.index, r.case),
            ));
        }
        let path = dir.join("runs.jsonl");
        let f = OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| GatewayError::io(&path, "cannot open it", e))?;
        Ok((
            Self {
                dir: dir.to_path_buf(),
                runs: Mutex::new(f),
                _lock: lock,
            },
            done,
        ))
    }

    /// Appends one run (one `write` of a whole line).
    pub fn append(&self, r: &RunRecord) -> Result<(), GatewayError> {
        let path = self.dir.join("runs.jsonl");
        let mut line = serde_json::to_string(r).map_err(|source| GatewayError::Json {
            path: path.clone(),
            source,
        })?;
        line.push('\n');
        let mut f = self.runs.lock().map_err(|_| GatewayError::ThreadPanicked {
            thread: "campaign worker",
            message: "a worker panicked while writing runs.jsonl".into(),
        })?;
        f.write_all(line.as_bytes())
            .map_err(|e| GatewayError::io(&path, "cannot append to it", e))
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.dir
    }
}

/// Sorts `runs` in campaign order (case, then index).
pub fn canonical_order(c: &Campaign, runs: &mut [RunRecord]) {
    let order: HashMap<&str, usize> = c
        .cases
        .iter()
        .enumerate()
        .map(|(i, k)| (k.name.as_str(), i))
        .collect();
    runs.sort_by_key(|r| {
        (
            order.get(r.case.as_str()).copied().unwrap_or(usize::MAX),
            r.index,
        )
    });
}

/// Rewrites `runs.jsonl` in campaign order and writes `summary.json`: the
/// same runs give the same bytes, however they were flown or sharded.
pub fn finish(dir: &Path, c: &Campaign, runs: &mut [RunRecord]) -> Result<Summary, GatewayError> {
    canonical_order(c, runs);
    let path = dir.join("runs.jsonl");
    let mut text = String::with_capacity(runs.len() * 700);
    for r in runs.iter() {
        let line = serde_json::to_string(r).map_err(|source| GatewayError::Json {
            path: path.clone(),
            source,
        })?;
        text.push_str(&line);
        text.push('\n');
    }
    write_atomic(&path, text.as_bytes())?;
    let summary = summarise(c, runs);
    write_json(&dir.join("summary.json"), &summary)?;
    Ok(summary)
}

/// Merges shard directories into `out`: the same campaign in each, no run
/// twice with different results. Returns the campaign and every run.
pub fn merge(
    dirs: &[PathBuf],
    out: &Path,
) -> Result<(Campaign, Vec<RunRecord>, OutDirLock), GatewayError> {
    let Some(first) = dirs.first() else {
        return Err(bad(out, "", "nothing to merge: name the shard directories"));
    };
    let read_campaign = |d: &Path| -> Result<Campaign, GatewayError> {
        let p = d.join("campaign.toml");
        let text = std::fs::read_to_string(&p).map_err(|e| {
            GatewayError::io(&p, "cannot read it (is this a campaign directory?)", e)
        })?;
        Campaign::parse(&p.display().to_string(), &text)
    };
    let c = read_campaign(first)?;
    let setup = read_shard(first)?.map(|s| s.setup).unwrap_or_default();
    let mut all: HashMap<(String, usize), (RunRecord, PathBuf)> = HashMap::new();
    for d in dirs {
        let other = read_campaign(d)?;
        if other.text != c.text {
            return Err(bad(
                d,
                "campaign.toml",
                format!(
                    "another campaign than {}'s: shards merge only with their own",
                    first.display()
                ),
            ));
        }
        let other_setup = read_shard(d)?.map(|s| s.setup).unwrap_or_default();
        if other_setup != setup {
            return Err(bad(
                d,
                "shard.json",
                format!(
                    "flown with {other_setup}, but {} with {setup}",
                    first.display()
                ),
            ));
        }
        for r in read_runs(d, &c, false)? {
            let key = (r.case.clone(), r.index);
            match all.get(&key) {
                Some((o, from)) if o != &r => {
                    return Err(bad(
                        d,
                        "runs.jsonl",
                        format!(
                            "run {} of `{}` differs from the one in {}: shards of one campaign must agree",
                            r.index,
                            r.case,
                            from.display()
                        ),
                    ));
                }
                Some(_) => {}
                None => {
                    all.insert(key, (r, d.clone()));
                }
            }
        }
    }
    if let Ok(t) = std::fs::read_to_string(out.join("campaign.toml"))
        && t != c.text
    {
        return Err(bad(
            out,
            "campaign.toml",
            "holds another campaign; merge into a new directory",
        ));
    }
    let lock = prepare_out_dir(out)?;
    write_atomic(&out.join("campaign.toml"), c.text.as_bytes())?;
    write_json(
        &out.join("shard.json"),
        &ShardFile {
            index: 0,
            count: 1,
            setup,
            merged_from: dirs.iter().map(|d| d.display().to_string()).collect(),
        },
    )?;
    let runs = all.into_values().map(|(r, _)| r).collect();
    Ok((c, runs, lock))
}
