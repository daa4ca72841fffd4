//! A campaign's output directory:
//! - `campaign.toml`: the campaign flown, to resume and merge against;
//! - `shard.json`: which shard it holds, and what else the runs depend on
//!   (digests of the profile, mission and parameters);
//! - `runs.jsonl`: one run per line, appended as runs land, so an
//!   interrupted campaign resumes where it stopped;
//! - at the end `summary.json` and `report.md`.
//!
//! `runs.jsonl` is read line by line into [`RunStats`] (about 100 bytes a
//! run) and rewritten in campaign order by copying lines, so finishing a
//! campaign of a million runs holds no run object in memory.

use std::collections::{HashMap, HashSet};
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, BufWriter, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use crate::error::GatewayError;
use crate::out::flight_logs::{OutDirLock, lock_out_dir};
use crate::out::report::{write_atomic, write_json};
use crate::sim::campaign::Campaign;
use crate::sim::montecarlo::{RunRecord, RunStats, Shard, Summary, reason_kind, summarise};

/// `shard.json`: which part of the campaign a directory holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardFile {
    /// 0-based shard index.
    pub index: usize,
    /// Shards in all.
    pub count: usize,
    /// What else the runs depend on, as [`setup_of`] writes it: digests
    /// of the profile (with its DBC, bus map and calibration), the mission
    /// and the autopilot parameters. Compared on resume and merge.
    #[serde(default)]
    pub setup: String,
    /// The files behind `setup`, for people (not compared).
    #[serde(default)]
    pub files: String,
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

fn fnv(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h = (h ^ u64::from(*b)).wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// What the runs depend on besides the campaign, by content (not by the
/// files' paths): the profile as resolved (its file with the paths left
/// out, the DBC's messages and the bus map, or the DroneCAN setup; the
/// calibration, home and mission) and the autopilot parameters, as
/// FNV-1a digests of their text. Returns (setup, the files, for people).
pub fn setup_of(
    profile: &crate::profile::Profile,
    params: &controller::AutopilotParams,
) -> (String, String) {
    let mut spec = profile.spec.clone();
    spec.dbc = None;
    spec.busmap = None;
    spec.mission = PathBuf::new();
    let bus = match &profile.bus {
        crate::profile::Bus::Dbc(d) => format!("{:?}{:?}", d.db.messages, d.map),
        crate::profile::Bus::DroneCan(d) => format!("{d:?}"),
    };
    let airframe = format!(
        "{}{bus}{:?}{:?}{:?}{:?}",
        serde_json::to_string(&spec).unwrap_or_default(),
        profile.calibration,
        profile.safety_switch,
        profile.home,
        profile.mission
    );
    let params = serde_json::to_string(params).unwrap_or_default();
    (
        format!(
            "airframe and mission {:016x}, parameters {:016x}",
            fnv(airframe.as_bytes()),
            fnv(params.as_bytes())
        ),
        format!("profile {}, mission {}", profile.file, profile.mission_file),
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

/// The shard count that results already on disk fix for a shard directory
/// `out`: its own `shard.json` (a requeued task), else that of its
/// siblings named `shard-*`, as a job array writes them (a partial
/// resubmission into the same results directory; merged directories are
/// left out). Siblings that disagree are an error. Returns the count and
/// the file it was read from.
pub fn existing_shard_count(out: &Path) -> Result<Option<(usize, PathBuf)>, GatewayError> {
    if let Some(s) = read_shard(out)? {
        return Ok(Some((s.count, out.join("shard.json"))));
    }
    let Some(parent) = out.parent().filter(|p| p.is_dir()) else {
        return Ok(None);
    };
    let entries =
        std::fs::read_dir(parent).map_err(|e| GatewayError::io(parent, "cannot list it", e))?;
    let mut found: Option<(usize, PathBuf)> = None;
    let mut dirs: Vec<PathBuf> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.is_dir()
                && p.as_path() != out
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("shard-"))
        })
        .collect();
    dirs.sort();
    for d in dirs {
        let Ok(Some(s)) = read_shard(&d) else {
            continue;
        };
        if !s.merged_from.is_empty() {
            continue;
        }
        match &found {
            Some((n, f)) if *n != s.count => {
                return Err(bad(
                    &d,
                    "shard.json",
                    format!(
                        "holds a shard of {} while {} holds one of {n}: two campaigns share the results directory {}",
                        s.count,
                        f.display(),
                        parent.display()
                    ),
                ));
            }
            Some(_) => {}
            None => found = Some((s.count, d.join("shard.json"))),
        }
    }
    Ok(found)
}

/// What [`scan`] found in a `runs.jsonl`.
#[derive(Debug, Default)]
pub struct Scan {
    /// Each run's stats, in file order.
    pub stats: Vec<RunStats>,
    /// Where each run's line is: (byte offset, length with its newline).
    pub lines: Vec<(u64, u32)>,
    /// The reasons runs ended, by kind ([`RunStats::why`] indexes it).
    pub reasons: Vec<String>,
}

impl Scan {
    fn reason(&mut self, why: &str) -> usize {
        let kind = reason_kind(why);
        match self.reasons.iter().position(|r| r == kind) {
            Some(i) => i,
            None => {
                self.reasons.push(kind.to_string());
                self.reasons.len() - 1
            }
        }
    }

    /// (case index, run index) of every run.
    pub fn keys(&self) -> HashSet<(usize, usize)> {
        self.stats.iter().map(|s| (s.case, s.index)).collect()
    }
}

/// Reads `runs.jsonl` of `dir` line by line (none: empty). A last line
/// cut short (a process killed mid-write) is dropped, and with `repair`
/// cut from the file; any other bad line is an error with its number.
/// Every run must be one of `c`'s, once.
pub fn scan(dir: &Path, c: &Campaign, repair: bool) -> Result<Scan, GatewayError> {
    let path = dir.join("runs.jsonl");
    let file = match File::open(&path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Scan::default()),
        Err(e) => return Err(GatewayError::io(&path, "cannot read it", e)),
    };
    let case_of: HashMap<&str, usize> = c
        .cases
        .iter()
        .enumerate()
        .map(|(i, k)| (k.name.as_str(), i))
        .collect();
    let mut out = Scan::default();
    let mut seen: HashMap<(usize, usize), usize> = HashMap::new();
    let mut reader = BufReader::new(file);
    let (mut line, mut offset, mut n) = (String::new(), 0u64, 0usize);
    loop {
        line.clear();
        let len = reader
            .read_line(&mut line)
            .map_err(|e| GatewayError::io(&path, "cannot read it", e))?;
        if len == 0 {
            break;
        }
        n += 1;
        let parsed = serde_json::from_str::<RunRecord>(line.trim_end());
        let complete = line.ends_with('\n');
        match parsed {
            Ok(r) if complete => {
                let case = match case_of.get(r.case.as_str()) {
                    Some(k) if r.index < c.runs => *k,
                    _ => {
                        return Err(bad(
                            dir,
                            "runs.jsonl",
                            format!(
                                "line {n}: run {} of case `{}` is not in campaign `{}` ({} runs per case)",
                                r.index, r.case, c.name, c.runs
                            ),
                        ));
                    }
                };
                if let Some(first) = seen.insert((case, r.index), n) {
                    return Err(bad(
                        dir,
                        "runs.jsonl",
                        format!(
                            "line {n}: run {} of `{}` again (first on line {first})",
                            r.index, r.case
                        ),
                    ));
                }
                let why = out.reason(&r.why_ended);
                out.stats.push(RunStats::of(&r, case, why));
                out.lines.push((offset, len as u32));
            }
            // Only the last line may be cut short; a blank last line is dropped too.
            _ if !complete || line.trim().is_empty() => {
                let mut rest = [0u8; 1];
                let at_end = reader.read(&mut rest).map_or(true, |k| k == 0);
                if !at_end {
                    return Err(bad(dir, "runs.jsonl", format!("line {n} is blank")));
                }
                if repair {
                    let f = OpenOptions::new()
                        .write(true)
                        .open(&path)
                        .map_err(|e| GatewayError::io(&path, "cannot open it", e))?;
                    f.set_len(offset)
                        .map_err(|e| GatewayError::io(&path, "cannot cut its last line", e))?;
                    if !line.trim().is_empty() {
                        eprintln!(
                            "{}: dropped line {n}, cut short (a process killed while writing it); that run is flown again",
                            path.display()
                        );
                    }
                }
                break;
            }
            Err(e) => return Err(bad(dir, "runs.jsonl", format!("line {n}: {e}"))),
            Ok(_) => {}
        }
        offset += len as u64;
    }
    Ok(out)
}

/// Checks that `dir` holds campaign `c` (by what its runs depend on: a
/// changed description, claim or comment is taken over, a changed case or
/// distribution refused) and `shard`; a new directory must be empty.
fn check_dir(
    dir: &Path,
    c: &Campaign,
    shard: Shard,
    setup: &(String, String),
) -> Result<(), GatewayError> {
    let toml = dir.join("campaign.toml");
    let held = match std::fs::read_to_string(&toml) {
        Ok(t) => Some(t),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(GatewayError::io(&toml, "cannot read it", e)),
    };
    let Some(held) = held else {
        let stray = std::fs::read_dir(dir)
            .map_err(|e| GatewayError::io(dir, "cannot list it", e))?
            .filter_map(Result::ok)
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .find(|n| n != ".hil.lock");
        if let Some(name) = stray {
            return Err(bad(
                dir,
                "",
                format!(
                    "not a campaign directory (it holds `{name}` but no campaign.toml): choose a new or empty --out"
                ),
            ));
        }
        return Ok(());
    };
    if held != c.text {
        let old = Campaign::parse(&toml.display().to_string(), &held)?;
        if old.flight_key() != c.flight_key() {
            return Err(bad(
                dir,
                "campaign.toml",
                format!(
                    "holds another campaign, or a version of {} whose cases, draws or seed differ; resume with that file or choose another --out",
                    c.file
                ),
            ));
        }
    }
    match read_shard(dir)? {
        None => Err(bad(
            dir,
            "shard.json",
            "missing: not a campaign directory, or a damaged one",
        )),
        Some(s) if (s.index, s.count) != (shard.index, shard.count) => Err(bad(
            dir,
            "shard.json",
            format!(
                "holds shard {}/{}, not {shard}; pass --shard {}/{} to resume it",
                s.index, s.count, s.index, s.count
            ),
        )),
        Some(s) if s.setup != setup.0 => Err(bad(
            dir,
            "shard.json",
            format!(
                "its runs were flown with another airframe, mission or parameters ({}: {}), not {} ({}); resume with the same --profile, --mission and --params",
                s.files, s.setup, setup.1, setup.0
            ),
        )),
        Some(_) => Ok(()),
    }
}

/// An open campaign directory being flown into.
pub struct CampaignDir {
    dir: PathBuf,
    runs: Mutex<File>,
    _lock: OutDirLock,
}

impl CampaignDir {
    /// Opens (or creates) `dir` for `c`'s `shard` flown with `setup`
    /// ([`setup_of`]): a directory that holds something else is refused
    /// before anything in it is touched. Returns the runs already in it.
    pub fn open(
        dir: &Path,
        c: &Campaign,
        shard: Shard,
        setup: &(String, String),
    ) -> Result<(Self, Scan), GatewayError> {
        let lock = lock_out_dir(dir)?;
        check_dir(dir, c, shard, setup)?;
        let done = scan(dir, c, true)?;
        if let Some(r) = done.stats.iter().find(|r| !shard.owns(r.index)) {
            return Err(bad(
                dir,
                "runs.jsonl",
                format!("run {} is not shard {shard}'s", r.index),
            ));
        }
        write_atomic(&dir.join("campaign.toml"), c.text.as_bytes())?;
        write_json(
            &dir.join("shard.json"),
            &ShardFile {
                index: shard.index,
                count: shard.count,
                setup: setup.0.clone(),
                files: setup.1.clone(),
                merged_from: Vec::new(),
            },
        )?;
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

/// Writes `out/runs.jsonl` from lines of `sources` in campaign order
/// (case, then index): `picks` are (case, index, source, offset, length).
fn write_ordered(
    out: &Path,
    sources: &[PathBuf],
    picks: &mut [(usize, usize, usize, u64, u32)],
) -> Result<(), GatewayError> {
    picks.sort_by_key(|p| (p.0, p.1));
    let path = out.join("runs.jsonl");
    let tmp = out.join(format!(".runs.jsonl.tmp{}", std::process::id()));
    let write = || -> std::io::Result<()> {
        let mut files: Vec<File> = sources
            .iter()
            .map(|d| File::open(d.join("runs.jsonl")))
            .collect::<Result<_, _>>()?;
        let mut w = BufWriter::with_capacity(1 << 16, File::create(&tmp)?);
        let mut buf = Vec::new();
        for &(_, _, src, offset, len) in picks.iter() {
            let f = &mut files[src];
            f.seek(SeekFrom::Start(offset))?;
            buf.resize(len as usize, 0);
            f.read_exact(&mut buf)?;
            w.write_all(&buf)?;
        }
        w.into_inner().map_err(|e| e.into_error())?.sync_all()?;
        std::fs::rename(&tmp, &path)
    };
    write().map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        GatewayError::io(&path, "cannot rewrite it in campaign order", e)
    })
}

/// Rewrites `runs.jsonl` in campaign order and writes `summary.json`: the
/// same runs give the same bytes, however they were flown or sharded.
pub fn finish(dir: &Path, c: &Campaign) -> Result<(Summary, Scan), GatewayError> {
    let s = scan(dir, c, false)?;
    let mut picks: Vec<_> = s
        .stats
        .iter()
        .zip(&s.lines)
        .map(|(r, &(o, l))| (r.case, r.index, 0, o, l))
        .collect();
    if !picks.is_sorted_by_key(|p| (p.0, p.1)) {
        write_ordered(dir, &[dir.to_path_buf()], &mut picks)?;
    }
    let summary = summarise(c, &s.stats);
    write_json(&dir.join("summary.json"), &summary)?;
    Ok((summary, s))
}

/// Merges shard directories into `out` (a new directory, not one of
/// them): the same campaign and setup in each, no run twice with
/// different results. Writes `runs.jsonl` in campaign order and
/// `summary.json`.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<(Campaign, Summary, Scan), GatewayError> {
    let Some(first) = dirs.first() else {
        return Err(bad(out, "", "nothing to merge: name the shard directories"));
    };
    distinct_dirs(dirs, out)?;
    let read_campaign = |d: &Path| -> Result<Campaign, GatewayError> {
        let p = d.join("campaign.toml");
        let text = std::fs::read_to_string(&p).map_err(|e| {
            GatewayError::io(&p, "cannot read it (is this a campaign directory?)", e)
        })?;
        Campaign::parse(&p.display().to_string(), &text)
    };
    let c = read_campaign(first)?;
    let setup_in = |d: &Path| -> Result<String, GatewayError> {
        read_shard(d)?
            .map(|s| s.setup)
            .ok_or_else(|| bad(d, "shard.json", "missing: not a campaign directory"))
    };
    let setup = setup_in(first)?;
    let mut picks = Vec::new();
    let mut at: HashMap<(usize, usize), (usize, u64, u32)> = HashMap::new();
    for (src, d) in dirs.iter().enumerate() {
        let other = read_campaign(d)?;
        if other.flight_key() != c.flight_key() {
            return Err(bad(
                d,
                "campaign.toml",
                format!(
                    "another campaign than {}'s: shards merge only with their own",
                    first.display()
                ),
            ));
        }
        if setup_in(d)? != setup {
            return Err(bad(
                d,
                "shard.json",
                format!(
                    "flown with another airframe, mission or parameters than {}",
                    first.display()
                ),
            ));
        }
        let s = scan(d, &c, false)?;
        for (r, &(offset, len)) in s.stats.iter().zip(&s.lines) {
            let key = (r.case, r.index);
            if let Some(&(o_src, o_off, o_len)) = at.get(&key) {
                let a = read_line(&dirs[o_src], o_off, o_len)?;
                let b = read_line(d, offset, len)?;
                if a != b {
                    return Err(bad(
                        d,
                        "runs.jsonl",
                        format!(
                            "run {} of `{}` differs from the one in {}: shards of one campaign must agree",
                            r.index,
                            c.cases[r.case].name,
                            dirs[o_src].display()
                        ),
                    ));
                }
                continue;
            }
            at.insert(key, (src, offset, len));
            picks.push((r.case, r.index, src, offset, len));
        }
    }
    let _lock = lock_out_dir(out)?;
    match std::fs::read_to_string(out.join("campaign.toml")) {
        Ok(t) if Campaign::parse("", &t).map(|o| o.flight_key()).ok() != Some(c.flight_key()) => {
            return Err(bad(
                out,
                "campaign.toml",
                "holds another campaign; merge into a new directory",
            ));
        }
        Ok(_) => {}
        Err(_) => check_dir(out, &c, Shard::ALL, &(setup.clone(), String::new()))?,
    }
    write_atomic(&out.join("campaign.toml"), c.text.as_bytes())?;
    write_json(
        &out.join("shard.json"),
        &ShardFile {
            index: 0,
            count: 1,
            setup,
            files: read_shard(first)?.map(|s| s.files).unwrap_or_default(),
            merged_from: dirs.iter().map(|d| d.display().to_string()).collect(),
        },
    )?;
    write_ordered(out, dirs, &mut picks)?;
    let (summary, scan) = finish(out, &c)?;
    Ok((c, summary, scan))
}

/// The shards are distinct directories, none of them `out`.
fn distinct_dirs(dirs: &[PathBuf], out: &Path) -> Result<(), GatewayError> {
    let canon = |d: &Path| std::fs::canonicalize(d).unwrap_or_else(|_| d.to_path_buf());
    let mut seen_dirs = HashSet::new();
    for d in dirs {
        if !seen_dirs.insert(canon(d)) {
            return Err(bad(d, "", "named twice"));
        }
    }
    if seen_dirs.contains(&canon(out)) {
        return Err(bad(
            out,
            "",
            "is one of the shards: merge into a new directory",
        ));
    }
    Ok(())
}

fn read_line(dir: &Path, offset: u64, len: u32) -> Result<Vec<u8>, GatewayError> {
    let path = dir.join("runs.jsonl");
    let mut f = File::open(&path).map_err(|e| GatewayError::io(&path, "cannot read it", e))?;
    let mut buf = vec![0; len as usize];
    f.seek(SeekFrom::Start(offset))
        .and_then(|_| f.read_exact(&mut buf))
        .map_err(|e| GatewayError::io(&path, "cannot read it", e))?;
    Ok(buf)
}
