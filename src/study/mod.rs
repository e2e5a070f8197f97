//! Studies of many independent runs (Monte Carlo, gain maps) as numbered work items that can
//! be split across processes and machines and merged back bit for bit.
//!
//! One model serves every study:
//!
//! - **Work items** are numbered `0..items` in one global order (run `i` of a Monte Carlo
//!   study, grid point `i·n2 + j` of a gain map, row-major).
//! - **Randomness** of item `i` derives from the master seed and `i` alone
//!   ([`item_seed`]), so an item gives the same bits whatever the shard or thread count.
//! - **A shard** `K/N` ([`Shard`]) runs the items with `i mod N = K`. `--shard auto` reads
//!   `K` and `N` from the variables an array job's scheduler sets ([`Shard::from_scheduler`]).
//! - **A manifest** beside each shard's output (feature `scenario-files`,
//!   `Manifest`) records what was run; `merge` checks the manifests and
//!   interleaves the shards' rows back into global order, which gives exactly the bytes of
//!   an unsharded run, and `resume` tells whether a shard's output is already complete.

use std::fmt;
use std::io::Write;

#[cfg(feature = "scenario-files")]
mod manifest;
#[cfg(feature = "scenario-files")]
pub use manifest::{Manifest, Resume, StudyKind, manifest_path, merge, resume, scenario_hash, write_manifest};

/// Why a study cannot run or its shards cannot be merged; the message names the option,
/// variable or file and the bad value.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StudyError {
    /// A `--shard` value that is not `K/N` with `0 ≤ K < N`, or `auto`.
    #[error("`--shard {spec}`: {reason}")]
    Shard {
        /// The value given.
        spec: String,
        /// What is wrong with it.
        reason: String,
    },
    /// `--shard auto` found no usable scheduler variables, or inconsistent ones.
    #[error("`--shard auto`: {0}")]
    Scheduler(String),
    /// Shards that do not form one complete study.
    #[error("cannot merge: {0}")]
    Merge(String),
    /// A work item that could not be set up (a drawn plant the scenario rejects).
    #[error("work item {index}: {message}")]
    Item {
        /// The item's global index.
        index: usize,
        /// What went wrong.
        message: String,
    },
    /// A `--threads` value rayon cannot honour.
    #[error("`--threads`: {0}")]
    Threads(String),
    /// A file that cannot be read or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
}

/// The seed of work item `index` of a study with master seed `master`: output number
/// `index` (0-based) of the SplitMix64 generator seeded with `master`, computed directly,
/// `mix(master + (index + 1)·0x9E3779B97F4A7C15)` with SplitMix64's finaliser `mix`.
///
/// It depends on `(master, index)` only, so any process can compute any item's seed, and
/// items of one study get well-separated seeds (SplitMix64 is the generator Java's
/// `SplittableRandom` and the xoshiro authors use for exactly this seeding).
pub fn item_seed(master: u64, index: u64) -> u64 {
    const GOLDEN_GAMMA: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut z = master.wrapping_add(index.wrapping_add(1).wrapping_mul(GOLDEN_GAMMA));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Shard `index` of `count`: the work items `i` with `i mod count = index`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "ShardFields", into = "ShardFields")]
pub struct Shard {
    index: usize,
    count: usize,
}

/// The serialised form of a [`Shard`], validated on the way in.
#[derive(serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct ShardFields {
    index: usize,
    count: usize,
}

impl TryFrom<ShardFields> for Shard {
    type Error = StudyError;
    fn try_from(f: ShardFields) -> Result<Self, StudyError> {
        Shard::new(f.index, f.count)
    }
}

impl From<Shard> for ShardFields {
    fn from(s: Shard) -> Self {
        ShardFields { index: s.index, count: s.count }
    }
}

/// The variables `--shard auto` reads, per scheduler, as `(name, K variable, N variable)`.
const SCHEDULERS: [(&str, &str, &str); 3] = [
    ("Slurm", "SLURM_ARRAY_TASK_ID", "SLURM_ARRAY_TASK_COUNT"),
    ("AWS Batch", "AWS_BATCH_JOB_ARRAY_INDEX", "AWS_BATCH_JOB_ARRAY_SIZE"),
    ("Kubernetes", "JOB_COMPLETION_INDEX", "FLEXARM_SHARD_COUNT"),
];

impl Shard {
    /// The whole study, `0/1`.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Shard `index` of `count`.
    ///
    /// # Errors
    /// [`StudyError::Shard`] unless `count ≥ 1` and `index < count`.
    pub fn new(index: usize, count: usize) -> Result<Self, StudyError> {
        let spec = || format!("{index}/{count}");
        if count == 0 {
            return Err(StudyError::Shard { spec: spec(), reason: "N must be at least 1".into() });
        }
        if index >= count {
            return Err(StudyError::Shard {
                spec: spec(),
                reason: format!("K must be below N (K is 0-based: 0..={}), got K = {index}", count - 1),
            });
        }
        Ok(Shard { index, count })
    }

    /// Parses `K/N`, or `auto` with the scheduler variables looked up by `env` (pass
    /// `|name| std::env::var(name).ok()` for the process environment).
    ///
    /// # Errors
    /// [`StudyError::Shard`] for a malformed or out-of-range `K/N`; as
    /// [`Shard::from_scheduler`] for `auto`.
    pub fn parse(spec: &str, env: impl Fn(&str) -> Option<String>) -> Result<Self, StudyError> {
        let spec = spec.trim();
        if spec == "auto" {
            return Shard::from_scheduler(env);
        }
        let bad = |reason: String| StudyError::Shard { spec: spec.to_owned(), reason };
        let Some((k, n)) = spec.split_once('/') else {
            return Err(bad("expected K/N (0 <= K < N) or `auto`".into()));
        };
        let whole = |what: &str, s: &str| {
            s.trim().parse::<usize>().map_err(|_| bad(format!("{what} must be a whole number >= 0, got `{s}`")))
        };
        let (k, n) = (whole("K", k)?, whole("N", n)?);
        Shard::new(k, n).map_err(|e| match e {
            StudyError::Shard { reason, .. } => bad(reason),
            other => other,
        })
    }

    /// `K` and `N` from an array job's variables, looked up by `env`:
    ///
    /// - Slurm: `K = SLURM_ARRAY_TASK_ID − SLURM_ARRAY_TASK_MIN`, `N = SLURM_ARRAY_TASK_COUNT`;
    ///   an array with `SLURM_ARRAY_TASK_STEP` other than 1, or whose `SLURM_ARRAY_TASK_MAX`
    ///   shows gaps, is refused (its task ids are not `0..N` after the shift);
    /// - AWS Batch: `K = AWS_BATCH_JOB_ARRAY_INDEX`, `N = AWS_BATCH_JOB_ARRAY_SIZE`;
    /// - Kubernetes Indexed Job: `K = JOB_COMPLETION_INDEX`, `N = FLEXARM_SHARD_COUNT` (set
    ///   it in the Job manifest: Kubernetes does not expose the completion count).
    ///
    /// Where several schedulers' variables are set they must agree.
    ///
    /// # Errors
    /// [`StudyError::Scheduler`] when no index variable is set, `N` is missing, a value is
    /// not a whole number, the values are out of range, or two schedulers disagree.
    pub fn from_scheduler(env: impl Fn(&str) -> Option<String>) -> Result<Self, StudyError> {
        let err = |m: String| StudyError::Scheduler(m);
        let number = |name: &str| -> Result<Option<usize>, StudyError> {
            match env(name) {
                None => Ok(None),
                Some(v) => v
                    .trim()
                    .parse::<usize>()
                    .map(Some)
                    .map_err(|_| err(format!("{name} = `{v}` is not a whole number >= 0"))),
            }
        };
        let mut found: Vec<(&str, Shard)> = Vec::new();
        for (scheduler, k_var, n_var) in SCHEDULERS {
            let Some(mut k) = number(k_var)? else { continue };
            let Some(n) = number(n_var)? else {
                let hint =
                    if scheduler == "Kubernetes" { " (set it in the Job manifest to .spec.completions)" } else { "" };
                return Err(err(format!("{k_var} is set but {n_var} is not set: the shard count N is missing{hint}")));
            };
            if scheduler == "Slurm" {
                let min = number("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
                if let Some(step) = number("SLURM_ARRAY_TASK_STEP")?.filter(|&s| s != 1) {
                    return Err(err(format!(
                        "SLURM_ARRAY_TASK_STEP = {step}: only arrays with step 1 (--array=0-{}) map onto shards",
                        n.saturating_sub(1)
                    )));
                }
                if let Some(max) = number("SLURM_ARRAY_TASK_MAX")? {
                    if max < min || max - min + 1 != n {
                        return Err(err(format!(
                            "SLURM_ARRAY_TASK_MIN..MAX = {min}..{max} does not hold SLURM_ARRAY_TASK_COUNT = {n} \
                             consecutive tasks (use a contiguous --array=A-B)"
                        )));
                    }
                }
                k = k
                    .checked_sub(min)
                    .ok_or_else(|| err(format!("SLURM_ARRAY_TASK_ID = {k} is below SLURM_ARRAY_TASK_MIN = {min}")))?;
            }
            let shard = Shard::new(k, n).map_err(|e| match e {
                StudyError::Shard { reason, .. } => {
                    err(format!("{scheduler} gives shard {k}/{n} ({k_var}, {n_var}): {reason}"))
                }
                other => other,
            })?;
            found.push((scheduler, shard));
        }
        match found.as_slice() {
            [] => Err(err(format!(
                "no scheduler variables set (looked for {})",
                SCHEDULERS.iter().map(|s| s.1).collect::<Vec<_>>().join(", ")
            ))),
            [(_, first), rest @ ..] => match rest.iter().find(|(_, s)| s != first) {
                Some((other, s)) => {
                    Err(err(format!("the schedulers disagree: {} says {first}, {other} says {s}", found[0].0)))
                }
                None => Ok(*first),
            },
        }
    }

    /// `K`, 0-based.
    pub fn index(&self) -> usize {
        self.index
    }

    /// `N`.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Whether work item `item` belongs to this shard.
    pub fn contains(&self, item: usize) -> bool {
        item % self.count == self.index
    }

    /// This shard's items of a study of `items`, in global order.
    pub fn items(&self, items: usize) -> impl ExactSizeIterator<Item = usize> + Clone + use<> {
        (self.index..items.max(self.index)).step_by(self.count)
    }

    /// How many of a study's `items` this shard runs.
    pub fn len(&self, items: usize) -> usize {
        self.items(items).len()
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Runs `work` on every item of `shard` (of a study of `items`) and hands the results to
/// `sink` in global order, a chunk of items at a time, so memory stays bounded however large
/// the study. With the `parallel` feature each chunk runs on rayon: on a pool of `threads`
/// threads, or on rayon's global pool for `None`. `on_item` is called once per finished
/// item (progress display), from whichever thread ran it.
///
/// The results, and their order, do not depend on `threads`.
///
/// # Errors
/// The first error of `work` or `sink` in global order; [`StudyError::Threads`] if the
/// thread pool cannot be built.
pub fn run_items<R: Send>(
    shard: Shard,
    items: usize,
    threads: Option<usize>,
    work: impl Fn(usize) -> Result<R, StudyError> + Sync,
    on_item: impl Fn() + Sync,
    mut sink: impl FnMut(R) -> Result<(), StudyError>,
) -> Result<(), StudyError> {
    /// Items computed before their rows are handed on: enough to keep every core busy,
    /// few enough that a 10⁶-item study does not sit in memory.
    const CHUNK: usize = 4096;
    let one = |i: usize| {
        let r = work(i);
        on_item();
        r
    };
    #[cfg(feature = "parallel")]
    let pool = match threads {
        Some(0) => return Err(StudyError::Threads("must be at least 1, got 0".into())),
        Some(t) => Some(
            rayon::ThreadPoolBuilder::new().num_threads(t).build().map_err(|e| StudyError::Threads(e.to_string()))?,
        ),
        None => None,
    };
    #[cfg(not(feature = "parallel"))]
    let _ = threads;
    let indices: Vec<usize> = shard.items(items).collect();
    for chunk in indices.chunks(CHUNK) {
        #[cfg(feature = "parallel")]
        let results: Vec<R> = {
            use rayon::prelude::*;
            let job = || chunk.par_iter().map(|&i| one(i)).collect::<Result<Vec<R>, StudyError>>();
            match &pool {
                Some(p) => p.install(job),
                None => job(),
            }?
        };
        #[cfg(not(feature = "parallel"))]
        let results: Vec<R> = chunk.iter().map(|&i| one(i)).collect::<Result<Vec<R>, StudyError>>()?;
        for r in results {
            sink(r)?;
        }
    }
    Ok(())
}

/// The CSV of `shard` of a study of `items` work items, to `out` (named `output` in
/// errors): the `header` line, then the line `line(r)` of the result `r = work(i)` of every
/// item `i` of the shard, in global order; run as [`run_items`] runs them, `on_item` after
/// each. This is the one writer of every study's rows, so the bytes of a shard are the
/// lines of the unsharded output whose items it holds, whatever the study.
///
/// # Errors
/// As [`run_items`]; [`StudyError::Io`] (path `output`) if `out` fails.
#[allow(clippy::too_many_arguments)]
pub fn write_csv<R: Send>(
    shard: Shard,
    items: usize,
    threads: Option<usize>,
    header: &str,
    work: impl Fn(usize) -> Result<R, StudyError> + Sync,
    on_item: impl Fn() + Sync,
    mut line: impl FnMut(R) -> String,
    out: &mut dyn Write,
    output: &str,
) -> Result<(), StudyError> {
    let io = |e: std::io::Error| StudyError::Io { path: output.to_owned(), message: format!("cannot write: {e}") };
    writeln!(out, "{header}").map_err(io)?;
    run_items(shard, items, threads, work, on_item, |r| out.write_all(line(r).as_bytes()).map_err(io))?;
    out.flush().map_err(io)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    fn env(vars: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let map: HashMap<String, String> = vars.iter().map(|(k, v)| (k.to_string(), v.to_string())).collect();
        move |name| map.get(name).cloned()
    }

    /// SplitMix64 run sequentially, the textbook way: the reference for [`item_seed`].
    fn splitmix_sequence(seed: u64, n: usize) -> Vec<u64> {
        let mut state = seed;
        (0..n)
            .map(|_| {
                state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
                let mut z = state;
                z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
                z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
                z ^ (z >> 31)
            })
            .collect()
    }

    #[test]
    fn item_seed_is_the_splitmix64_sequence_with_its_published_values() {
        // The reference outputs of SplitMix64 seeded with 1234567 (Vigna's splitmix64.c).
        let published = [6457827717110365317, 3203168211198807973, 9817491932198370423, 4593380528125082431];
        for (i, &v) in published.iter().enumerate() {
            assert_eq!(item_seed(1234567, i as u64), v);
        }
        for (i, v) in splitmix_sequence(42, 1000).into_iter().enumerate() {
            assert_eq!(item_seed(42, i as u64), v);
        }
    }

    #[test]
    fn shards_partition_the_items() {
        for n in 1..9 {
            let mut seen = vec![0; 23];
            for k in 0..n {
                let s = Shard::new(k, n).unwrap();
                assert_eq!(s.len(23), s.items(23).count());
                for i in s.items(23) {
                    assert!(s.contains(i));
                    seen[i] += 1;
                }
            }
            assert!(seen.iter().all(|&c| c == 1), "N = {n}: {seen:?}");
        }
        // More shards than items: the last ones are empty.
        assert_eq!(Shard::new(5, 7).unwrap().len(3), 0);
    }

    #[test]
    fn k_over_n_specs() {
        let none = env(&[]);
        assert_eq!(Shard::parse("2/3", &none).unwrap(), Shard::new(2, 3).unwrap());
        assert_eq!(Shard::parse("0/1", &none).unwrap(), Shard::ALL);
        for (spec, needle) in [
            ("3/3", "K must be below N"),
            ("-1/2", "K must be a whole number"),
            ("1/0", "N must be at least 1"),
            ("x", "expected K/N"),
            ("1/x", "N must be a whole number"),
        ] {
            let e = Shard::parse(spec, &none).unwrap_err().to_string();
            assert!(e.contains(needle) && e.contains(spec), "{spec}: {e}");
        }
    }

    #[test]
    fn slurm_array_variables() {
        let e = env(&[
            ("SLURM_ARRAY_TASK_ID", "12"),
            ("SLURM_ARRAY_TASK_MIN", "10"),
            ("SLURM_ARRAY_TASK_MAX", "13"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_STEP", "1"),
        ]);
        assert_eq!(Shard::parse("auto", e).unwrap(), Shard::new(2, 4).unwrap());
        let e = env(&[("SLURM_ARRAY_TASK_ID", "3"), ("SLURM_ARRAY_TASK_COUNT", "4")]);
        assert_eq!(Shard::from_scheduler(e).unwrap(), Shard::new(3, 4).unwrap());
        let step = env(&[
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
        ]);
        assert!(Shard::from_scheduler(step).unwrap_err().to_string().contains("SLURM_ARRAY_TASK_STEP = 2"));
        let gaps = env(&[
            ("SLURM_ARRAY_TASK_ID", "0"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_MAX", "9"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
        ]);
        assert!(Shard::from_scheduler(gaps).unwrap_err().to_string().contains("consecutive"));
        let no_n = env(&[("SLURM_ARRAY_TASK_ID", "0")]);
        assert!(Shard::from_scheduler(no_n).unwrap_err().to_string().contains("SLURM_ARRAY_TASK_COUNT is not"));
        let past = env(&[("SLURM_ARRAY_TASK_ID", "4"), ("SLURM_ARRAY_TASK_COUNT", "4")]);
        assert!(Shard::from_scheduler(past).unwrap_err().to_string().contains("K must be below N"));
    }

    #[test]
    fn aws_batch_array_variables() {
        let e = env(&[("AWS_BATCH_JOB_ARRAY_INDEX", "7"), ("AWS_BATCH_JOB_ARRAY_SIZE", "100")]);
        assert_eq!(Shard::from_scheduler(e).unwrap(), Shard::new(7, 100).unwrap());
        let no_n = env(&[("AWS_BATCH_JOB_ARRAY_INDEX", "7")]);
        assert!(Shard::from_scheduler(no_n).unwrap_err().to_string().contains("AWS_BATCH_JOB_ARRAY_SIZE is not set"));
        let junk = env(&[("AWS_BATCH_JOB_ARRAY_INDEX", "seven"), ("AWS_BATCH_JOB_ARRAY_SIZE", "100")]);
        assert!(Shard::from_scheduler(junk).unwrap_err().to_string().contains("`seven` is not a whole number"));
    }

    #[test]
    fn kubernetes_indexed_job_variables() {
        let e = env(&[("JOB_COMPLETION_INDEX", "99"), ("FLEXARM_SHARD_COUNT", "100")]);
        assert_eq!(Shard::from_scheduler(e).unwrap(), Shard::new(99, 100).unwrap());
        let no_n = env(&[("JOB_COMPLETION_INDEX", "3")]);
        let msg = Shard::from_scheduler(no_n).unwrap_err().to_string();
        assert!(msg.contains("FLEXARM_SHARD_COUNT is not set") && msg.contains("Job manifest"), "{msg}");
    }

    #[test]
    fn no_or_disagreeing_schedulers_are_errors() {
        let msg = Shard::from_scheduler(env(&[])).unwrap_err().to_string();
        assert!(msg.contains("no scheduler variables") && msg.contains("JOB_COMPLETION_INDEX"), "{msg}");
        let both = env(&[
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("JOB_COMPLETION_INDEX", "2"),
            ("FLEXARM_SHARD_COUNT", "4"),
        ]);
        let msg = Shard::from_scheduler(both).unwrap_err().to_string();
        assert!(msg.contains("disagree") && msg.contains("1/4") && msg.contains("2/4"), "{msg}");
        let agree = env(&[
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_COUNT", "4"),
            ("JOB_COMPLETION_INDEX", "2"),
            ("FLEXARM_SHARD_COUNT", "4"),
        ]);
        assert_eq!(Shard::from_scheduler(agree).unwrap(), Shard::new(2, 4).unwrap());
    }

    #[test]
    fn run_items_keeps_global_order_whatever_the_threads() {
        let shard = Shard::new(1, 3).unwrap();
        let collect = |threads| {
            let mut out = Vec::new();
            run_items(
                shard,
                10_000,
                threads,
                |i| Ok(item_seed(5, i as u64)),
                || {},
                |r| {
                    out.push(r);
                    Ok(())
                },
            )
            .unwrap();
            out
        };
        let expected: Vec<u64> = shard.items(10_000).map(|i| item_seed(5, i as u64)).collect();
        assert_eq!(collect(Some(1)), expected);
        assert_eq!(collect(Some(2)), expected);
        assert_eq!(collect(None), expected);
    }
}
