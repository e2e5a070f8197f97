//! Sharded studies: the same bits sharded or not, whatever the thread count; manifests,
//! merge refusals and resume.

use std::path::{Path, PathBuf};
use std::time::Instant;

use flexarm::model::Arm;
use flexarm::montecarlo::{MonteCarlo, Row, Summary};
use flexarm::scenario::{HSpec, IntegratorKind, Scenario, UncertaintySpec};
use flexarm::stability::GainMap;
use flexarm::study::{self, Manifest, Resume, Shard, StudyKind};

/// The sharded layouts of the issue: 0/1, 0/3 + 1/3 + 2/3, 0/7 … 6/7.
const LAYOUTS: [usize; 3] = [1, 3, 7];

fn scratch_dir(name: &str) -> PathBuf {
    crate::common::scratch_dir(&format!("sweeps-{name}"))
}

/// fig5-bench over 1 s, sampled every 0.1 s, at the bench tolerances: short enough for
/// 10 000 runs several times over in a test.
fn short_bench() -> Scenario {
    let mut s = Scenario::built_in("fig5-bench").unwrap();
    s.t_end = 1.0;
    s.output_dt = 0.1;
    s.integrator.rtol = 1e-6;
    s.integrator.atol = 1e-9;
    s
}

fn montecarlo_kind(study: &MonteCarlo) -> StudyKind {
    StudyKind::Montecarlo { runs: study.runs(), seed: study.seed(), spread: study.spread() }
}

/// Runs `shard` of `study` into `dir/name` with its manifest, as the CLI does.
fn montecarlo_shard(study: &MonteCarlo, shard: Shard, threads: Option<usize>, path: &Path) -> Summary {
    let manifest = Manifest::new(montecarlo_kind(study), study.scenario(), shard, study.runs());
    assert_eq!(study::resume(path, &manifest, false).unwrap(), Resume::Redo);
    let mut file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let summary = study.write_csv(shard, threads, &mut file, "out", || {}).unwrap();
    drop(file);
    study::write_manifest(path, &manifest).unwrap();
    summary
}

fn merged(files: &[PathBuf]) -> Result<(Vec<u8>, Summary), study::StudyError> {
    let mut bytes = Vec::new();
    let mut summary = Summary::default();
    study::merge(files, &mut bytes, |line| {
        summary.add(&Row::from_csv(line).unwrap());
        Ok(())
    })?;
    Ok((bytes, summary))
}

#[test]
fn montecarlo_10000_runs_merge_to_the_unsharded_bytes_for_1_3_and_7_shards() {
    let started = Instant::now();
    let dir = scratch_dir("mc");
    let study = MonteCarlo::new(short_bench(), 10_000, 2024).unwrap();
    // The unsharded run: shard 0/1 is the whole study.
    let path = dir.join("unsharded.csv");
    let summary = montecarlo_shard(&study, Shard::ALL, Some(2), &path);
    let unsharded = std::fs::read(&path).unwrap();
    assert_eq!(summary.runs(), 10_000);
    assert_eq!(std::str::from_utf8(&unsharded).unwrap().lines().count(), 10_001);
    for n in LAYOUTS {
        let files: Vec<PathBuf> = (0..n)
            .map(|k| {
                if n == 1 {
                    return path.clone();
                }
                let path = dir.join(format!("mc-{k}of{n}.csv"));
                montecarlo_shard(&study, Shard::new(k, n).unwrap(), Some(2), &path);
                path
            })
            .collect();
        // Any order of the files on the command line.
        let mut reversed = files.clone();
        reversed.reverse();
        let (bytes, merged_summary) = merged(&reversed).unwrap();
        assert!(bytes == unsharded, "N = {n}: merged CSV differs from the unsharded one");
        assert_eq!(merged_summary, summary, "N = {n}");
    }
    // The rows are the library's own runs, in index order.
    let text = String::from_utf8(unsharded).unwrap();
    let row = Row::from_csv(text.lines().nth(1234 + 1).unwrap()).unwrap();
    assert_eq!(row, study.run_one(1234).unwrap());
    eprintln!("montecarlo 10 000 runs, 1 + 3 + 7 shards: {:.1} s", started.elapsed().as_secs_f64());
}

#[test]
fn the_thread_count_does_not_change_a_byte() {
    let study = MonteCarlo::new(short_bench(), 2_000, 7).unwrap();
    let bytes = |threads| {
        let mut out = Vec::new();
        study.write_csv(Shard::new(1, 3).unwrap(), threads, &mut out, "out", || {}).unwrap();
        out
    };
    let one = bytes(Some(1));
    assert!(one == bytes(Some(2)));
    assert!(one == bytes(None));
    let serial: String = study.run_serial().unwrap().iter().filter(|r| r.index % 3 == 1).map(Row::to_csv).collect();
    assert_eq!(String::from_utf8(one).unwrap(), format!("{}\n{serial}", Row::CSV_HEADER));
}

/// Writes `files[k]` as shard `k/N` (`N = files.len()`) with `write`, each with its
/// manifest for `kind` on `scenario`, as the CLI does; returns their merge.
fn shard_and_merge(
    files: &[PathBuf],
    kind: &StudyKind,
    scenario: &Scenario,
    items: usize,
    write: impl Fn(Shard, &mut Vec<u8>),
) -> Vec<u8> {
    let n = files.len();
    for (k, path) in files.iter().enumerate() {
        let shard = Shard::new(k, n).unwrap();
        let mut bytes = Vec::new();
        write(shard, &mut bytes);
        std::fs::write(path, bytes).unwrap();
        study::write_manifest(path, &Manifest::new(kind.clone(), scenario, shard, items)).unwrap();
    }
    let mut merged = Vec::new();
    study::merge(files, &mut merged, |_| Ok(())).unwrap();
    merged
}

#[test]
fn gain_map_shards_merge_to_the_plain_map_and_a_60_by_40_map_to_its_unsharded_bytes() {
    let started = Instant::now();
    let dir = scratch_dir("gm");
    let scenario = Scenario::built_in("fig5").unwrap();
    let prepared = scenario.prepare().unwrap();
    let (arm, bound): (&Arm, _) = (&prepared.arm, prepared.uncertainty);
    // The gain map's own part, computed for every layout: point i·n2 + j is (k1[i], k2[j])
    // in each shard, and the merged shards are the map computed the plain, serial way.
    let (k1, k2) = ([0.0, 5.0, 20.0], [0.0, 1.0, 8.0, 30.0]);
    let plain = GainMap::compute(arm, bound, &k1, &k2).unwrap().to_csv().into_bytes();
    let kind = StudyKind::GainMap { k1: "small".into(), k2: "small".into() };
    for n in LAYOUTS {
        let files: Vec<PathBuf> = (0..n).map(|k| dir.join(format!("small-{k}of{n}.csv"))).collect();
        let merged = shard_and_merge(&files, &kind, &scenario, 12, |shard, out| {
            GainMap::write_csv(arm, bound, &k1, &k2, shard, Some(2), out, "out", || {}).unwrap()
        });
        assert!(merged == plain, "N = {n}: merged gain map differs from the plain one");
    }

    // 60 x 40 (2400 points, a remainder of 6 for 7 shards): the unsharded map once, then
    // every layout through the same study writer `GainMap::write_csv` runs, with each
    // point's line taken from the unsharded map instead of computed again (a point is a
    // function of its two gains alone, as the small grid shows for every layout).
    let k1: Vec<f64> = (0..60).map(|i| 1.0 + i as f64).collect();
    let k2: Vec<f64> = (0..40).map(|j| 0.5 + 0.5 * j as f64).collect();
    let mut unsharded = Vec::new();
    GainMap::write_csv(arm, bound, &k1, &k2, Shard::ALL, None, &mut unsharded, "out", || {}).unwrap();
    let text = std::str::from_utf8(&unsharded).unwrap();
    let lines: Vec<String> = text.lines().skip(1).map(|l| format!("{l}\n")).collect();
    assert_eq!(lines.len(), 60 * 40);
    assert_eq!(text.lines().next(), Some(GainMap::CSV_HEADER));
    let kind = StudyKind::GainMap { k1: "1:60:60".into(), k2: "0.5:20:40".into() };
    for n in LAYOUTS {
        let files: Vec<PathBuf> = (0..n).map(|k| dir.join(format!("gm-{k}of{n}.csv"))).collect();
        let merged = shard_and_merge(&files, &kind, &scenario, 60 * 40, |shard, out| {
            let line = |i: usize| Ok(lines[i].clone());
            study::write_csv(shard, 60 * 40, Some(2), GainMap::CSV_HEADER, line, || {}, |l| l, out, "out").unwrap()
        });
        let shard_rows = std::fs::read_to_string(&files[n - 1]).unwrap().lines().count() - 1;
        assert_eq!(shard_rows, (60 * 40 - (n - 1)).div_ceil(n), "N = {n}: rows of shard {}", n - 1);
        assert!(merged == unsharded, "N = {n}: merged gain map differs from the unsharded one");
    }
    eprintln!("gain maps 3 x 4 and 60 x 40, 1 + 3 + 7 shards: {:.1} s", started.elapsed().as_secs_f64());
}

/// Three complete shards of a small Monte Carlo study in `dir`.
fn three_shards(dir: &Path, tag: &str, scenario: Scenario, seed: u64) -> Vec<PathBuf> {
    let study = MonteCarlo::new(scenario, 30, seed).unwrap();
    (0..3)
        .map(|k| {
            let path = dir.join(format!("{tag}-{k}.csv"));
            montecarlo_shard(&study, Shard::new(k, 3).unwrap(), Some(1), &path);
            path
        })
        .collect()
}

fn merge_error(files: &[PathBuf]) -> String {
    merged(files).map(|_| ()).unwrap_err().to_string()
}

#[test]
fn merging_other_studies_or_incomplete_shard_sets_is_refused() {
    let dir = scratch_dir("refuse");
    let a = three_shards(&dir, "a", short_bench(), 1);
    assert!(merged(&a).is_ok());
    let other_seed = three_shards(&dir, "seed", short_bench(), 2);
    let msg = merge_error(&[a[0].clone(), other_seed[1].clone(), a[2].clone()]);
    assert!(msg.contains("--seed 1 vs 2"), "{msg}");
    let mut longer = short_bench();
    longer.t_end = 1.5;
    let other_scenario = three_shards(&dir, "longer", longer, 1);
    let msg = merge_error(&[a[0].clone(), a[1].clone(), other_scenario[2].clone()]);
    assert!(msg.contains("scenario (hash)"), "{msg}");
    // A shard written by another version of flexarm.
    let manifest = study::manifest_path(&a[1]);
    let text = std::fs::read_to_string(&manifest).unwrap();
    let version = format!("\"{}\"", env!("CARGO_PKG_VERSION"));
    std::fs::write(&manifest, text.replace(&version, "\"0.0.1\"")).unwrap();
    let msg = merge_error(&a);
    assert!(msg.contains("flexarm version") && msg.contains("0.0.1"), "{msg}");
    std::fs::write(&manifest, text).unwrap();

    let msg = merge_error(&a[..2]);
    assert!(msg.contains("shard 2/3 missing"), "{msg}");
    let msg = merge_error(&[a[0].clone(), a[1].clone(), a[1].clone(), a[2].clone()]);
    assert!(msg.contains("shard 1/3 is given twice"), "{msg}");
    // A shard without its manifest is incomplete.
    let lonely = dir.join("lonely.csv");
    std::fs::copy(&a[2], &lonely).unwrap();
    let msg = merge_error(&[a[0].clone(), a[1].clone(), lonely]);
    assert!(msg.contains("no manifest") && msg.contains("incomplete"), "{msg}");
    // Truncated: a whole row lost, and a row cut in the middle.
    let csv = std::fs::read_to_string(&a[2]).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    std::fs::write(&a[2], lines[..lines.len() - 1].join("\n") + "\n").unwrap();
    let msg = merge_error(&a);
    assert!(msg.contains("has 9 rows") && msg.contains("holds 10"), "{msg}");
    std::fs::write(&a[2], &csv[..csv.len() - 5]).unwrap();
    let msg = merge_error(&a);
    assert!(msg.contains("cut off"), "{msg}");
}

#[test]
fn a_complete_shard_is_kept_and_a_partial_one_redone() {
    let dir = scratch_dir("resume");
    let study = MonteCarlo::new(short_bench(), 30, 5).unwrap();
    let shard = Shard::new(1, 3).unwrap();
    let path = dir.join("shard.csv");
    montecarlo_shard(&study, shard, Some(1), &path);
    let manifest = Manifest::new(montecarlo_kind(&study), study.scenario(), shard, 30);
    assert_eq!(study::resume(&path, &manifest, false).unwrap(), Resume::Complete);
    // Forced: redone, and the manifest is gone until the new rows are written.
    assert_eq!(study::resume(&path, &manifest, true).unwrap(), Resume::Redo);
    assert!(!study::manifest_path(&path).exists());
    // A killed job: rows cut short, manifest never written.
    let csv = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, &csv[..csv.len() / 2]).unwrap();
    assert_eq!(study::resume(&path, &manifest, false).unwrap(), Resume::Redo);
    // A manifest beside a file that was cut afterwards is not trusted either.
    study::write_manifest(&path, &manifest).unwrap();
    assert_eq!(study::resume(&path, &manifest, false).unwrap(), Resume::Redo);
    // Another study's output at the same path is redone, not kept.
    montecarlo_shard(&study, shard, Some(1), &path);
    let other = Manifest::new(StudyKind::Montecarlo { runs: 30, seed: 6, spread: 0.2 }, study.scenario(), shard, 30);
    assert_eq!(study::resume(&path, &other, false).unwrap(), Resume::Redo);
}

#[test]
fn a_diverging_run_is_a_row_with_diverged_true() {
    // An open-loop unstable plant (EI* = EI/l − lc/2 < 0, tiny inertia) without feedback.
    let mut s = Scenario::built_in("fig5").unwrap();
    s.plant.inertia_density = 1e-6;
    s.plant.damping = 0.0;
    s.plant.stiffness = 1e-3;
    s.plant.length = 10.0;
    s.controller.k1 = 0.0.into();
    s.controller.k2 = 0.0.into();
    s.t_end = 1.0;
    let study = MonteCarlo::new(s, 4, 3).unwrap();
    let rows = study.run_serial().unwrap();
    assert!(rows.iter().all(|r| r.diverged), "{rows:?}");
    let summary = Summary::of(&rows);
    assert_eq!((summary.runs(), summary.failures()), (4, 4));
    assert_eq!(summary.metric("final_error").unwrap().count, 0);
    let line = rows[0].to_csv();
    assert!(line.trim_end().ends_with(&format!(",true,{}", rows[0].steps)), "{line}");
}

#[test]
fn a_parameter_box_narrower_than_the_spread_leaves_every_run_as_the_study_without_it() {
    // `[uncertainty]` bounds what the certificates assume of the nominal plant; the runs
    // are drawn by the spread (±20 %), most of them outside I_p ∈ [0.045, 0.055]. The
    // reference is the same study without the table.
    let without = MonteCarlo::new(short_bench(), 40, 9).unwrap();
    let mut boxed = short_bench();
    boxed.uncertainty = Some(UncertaintySpec { inertia: Some([0.045, 0.055]), ..Default::default() });
    let with = MonteCarlo::new(boxed, 40, 9).unwrap();
    let rows = with.run_serial().expect("a draw outside the box is still a run of the study");
    let outside = rows.iter().filter(|r| !(0.045..=0.055).contains(&r.draw.plant.inertia_density)).count();
    assert!(outside > 10, "only {outside} of 40 draws leave the box");
    assert_eq!(rows, without.run_serial().unwrap());
}

/// fig5-bench at k2 = 64, μ = −0.6 under rk4 (its fast PD pole near rk4's stability edge).
fn near_rk4_edge(dt: f64) -> Scenario {
    let mut s = Scenario::built_in("fig5-bench").unwrap();
    s.controller.k2 = 64.0.into();
    s.h = HSpec::SineViscous { a: -0.3, mu: -0.6 };
    s.integrator.method = IntegratorKind::Rk4;
    s.integrator.dt = dt;
    s
}

/// The largest final distance of a segment's `κ` from its target.
fn final_error(s: &Scenario) -> f64 {
    let run = s.prepare().unwrap().run().unwrap();
    let t = &run.trajectory;
    let target = &s.target.kappa;
    (0..s.segments)
        .map(|i| {
            let k = t.kappa(t.len() - 1, i);
            (k.x - target[i][0]).hypot(k.y - target[i][1])
        })
        .fold(0.0, f64::max)
}

#[test]
fn the_fixed_step_check_names_the_nominal_loop_or_a_corner_whose_run_the_steps_carry_off() {
    let check = |s: Scenario| MonteCarlo::new(s, 10, 1).unwrap().fixed_step_leaves_the_flow();
    let nominal = check(near_rk4_edge(0.01)).expect("rk4 at 0.01 s leaves the nominal flow");
    assert!(
        nominal.contains("(the nominal loop, and ") && nominal.ends_with(" of the study's 128 corners)"),
        "{nominal}"
    );
    // At 4 ms the nominal loop passes, so the check must find a corner of the ±20 % box.
    let corner = check(near_rk4_edge(0.004)).expect("a corner leaves the flow at 4 ms");
    let at = corner.split(" of the study's 128 corners, the first ").nth(1).expect(&corner).trim_end_matches(')');
    let f: Vec<f64> = at.split(", ").map(|p| p.split(" × ").nth(1).unwrap().parse().unwrap()).collect();
    assert_eq!(f.len(), 7, "{corner}");
    // The claim, simulated: the nominal run at 4 ms settles; the named corner's blows up.
    let mut s = near_rk4_edge(0.004);
    assert!(final_error(&s) < 0.1);
    let p = &mut s.plant;
    (p.inertia_density, p.damping, p.elastic, p.stiffness, p.length) =
        (p.inertia_density * f[0], p.damping * f[1], p.elastic * f[2], p.stiffness * f[3], p.length * f[4]);
    s.controller.k1 = (20.0 * f[5]).into();
    s.controller.k2 = (64.0 * f[6]).into();
    let grown = final_error(&s);
    // Overflowed (NaN) or far off: not `grown < 1e6`.
    assert!(grown.is_nan() || grown > 1e6, "the corner's run ends {grown:e} from its target");
    // The parameter box of `[uncertainty]` is the robust certificate's: a corner outside
    // it (runs are drawn arbitrarily close to it) is still checked (found by review).
    let mut boxed = near_rk4_edge(0.004);
    boxed.uncertainty =
        Some(flexarm::scenario::UncertaintySpec { inertia: Some([0.04000001, 0.05999999]), ..Default::default() });
    assert_eq!(check(boxed), Some(corner.clone()));
    // Small enough a step, or an adaptive method: nothing to say.
    assert_eq!(check(near_rk4_edge(0.001)), None);
    let mut adaptive = near_rk4_edge(0.01);
    adaptive.integrator.method = IntegratorKind::Dopri5;
    assert_eq!(check(adaptive), None);
}

// ---- The same through the command-line tool.

/// The scheduler variables `--shard auto` reads: removed from every child, so a test run
/// inside an array job sees only what the test sets.
const SCHEDULER_VARS: [&str; 10] = [
    "SLURM_ARRAY_TASK_ID",
    "SLURM_ARRAY_TASK_MIN",
    "SLURM_ARRAY_TASK_MAX",
    "SLURM_ARRAY_TASK_COUNT",
    "SLURM_ARRAY_TASK_STEP",
    "AWS_BATCH_JOB_ARRAY_INDEX",
    "AWS_BATCH_JOB_ARRAY_SIZE",
    "JOB_COMPLETION_INDEX",
    "FLEXARM_SHARD_COUNT",
    "FLEXARM_UNUSED",
];

fn flexarm_env(args: &[&str], env: &[(&str, &str)]) -> std::process::Output {
    let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_flexarm"));
    cmd.args(args);
    for v in SCHEDULER_VARS {
        cmd.env_remove(v);
    }
    cmd.envs(env.iter().copied());
    cmd.output().unwrap()
}

fn flexarm(args: &[&str]) -> std::process::Output {
    flexarm_env(args, &[])
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn assert_bad_input(o: &std::process::Output, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "one line: {err}");
    for n in needles {
        assert!(err.contains(n), "`{n}` not in: {err}");
    }
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// The short fig5-bench as a scenario file in `dir`.
fn short_bench_file(dir: &Path) -> PathBuf {
    let path = dir.join("short.toml");
    std::fs::write(&path, format!("# fig5-bench over 1 s\n{}", short_bench().to_toml())).unwrap();
    path
}

#[test]
fn cli_montecarlo_shards_merge_to_the_unsharded_bytes_and_summary() {
    let dir = scratch_dir("cli-mc");
    let scenario = short_bench_file(&dir);
    let base = ["montecarlo", p(&scenario), "--runs", "500", "--seed", "11"];
    let run = |extra: &[&str]| {
        let o = flexarm(&[&base[..], extra].concat());
        assert!(o.status.success(), "{}", stderr(&o));
        o
    };
    let whole = dir.join("whole.csv");
    let whole_json = dir.join("whole.json");
    run(&["--out", p(&whole), "--summary", p(&whole_json), "--threads", "2"]);
    let reference = std::fs::read(&whole).unwrap();
    // Standard output and one thread: the same bytes; the text summary on stderr.
    let o = run(&["--threads", "1"]);
    assert!(o.stdout == reference);
    assert!(stderr(&o).contains("500 runs, 0 diverged") && stderr(&o).contains("final_error"), "{}", stderr(&o));
    // The rows are the library's.
    let study = MonteCarlo::new(short_bench(), 500, 11).unwrap();
    let mut library = Vec::new();
    study.write_csv(Shard::ALL, Some(1), &mut library, "lib", || {}).unwrap();
    assert!(library == reference);
    for n in [3usize, 7] {
        let files: Vec<PathBuf> = (0..n).map(|k| dir.join(format!("mc-{k}-{n}.csv"))).collect();
        for (k, f) in files.iter().enumerate() {
            run(&["--shard", &format!("{k}/{n}"), "--out", p(f), "--threads", "1"]);
            assert!(study::manifest_path(f).exists());
        }
        let merged = dir.join(format!("merged-{n}.csv"));
        let merged_json = dir.join(format!("merged-{n}.json"));
        let mut args = vec!["merge", p(&merged)];
        args.extend(files.iter().rev().map(|f| p(f)));
        args.extend(["--summary", p(&merged_json)]);
        let o = flexarm(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        assert!(std::fs::read(&merged).unwrap() == reference, "N = {n}");
        assert_eq!(std::fs::read_to_string(&merged_json).unwrap(), std::fs::read_to_string(&whole_json).unwrap());
    }
    let summary: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&whole_json).unwrap()).unwrap();
    assert_eq!(summary["runs"], 500);
    assert_eq!(summary["failures"], 0);
    assert_eq!(summary["metrics"]["final_error"]["count"], 500.0);
}

#[test]
fn cli_gain_map_shards_merge_to_the_unsharded_bytes() {
    let dir = scratch_dir("cli-gm");
    let grid = ["--k1", "0:40:6", "--k2", "0:12:4"];
    let o = flexarm(&[&["gain-map", "fig5"][..], &grid].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let reference = o.stdout;
    let files: Vec<PathBuf> = (0..5).map(|k| dir.join(format!("gm-{k}.csv"))).collect();
    for (k, f) in files.iter().enumerate() {
        let shard = format!("{k}/5");
        let o = flexarm(
            &[&["gain-map", "fig5"][..], &grid, &["--shard", &shard, "--out", p(f), "--threads", "2"]].concat(),
        );
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let merged = dir.join("merged.csv");
    let mut args = vec!["merge", p(&merged)];
    args.extend(files.iter().map(|f| p(f)));
    let o = flexarm(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::read(&merged).unwrap() == reference);
    assert!(o.stderr.is_empty(), "no Monte Carlo summary for a gain map: {}", stderr(&o));
}

#[test]
fn cli_bad_shards_and_threads_exit_2_with_a_message() {
    let dir = scratch_dir("cli-bad");
    let out = dir.join("x.csv");
    let mc =
        |extra: &[&str]| flexarm(&[&["montecarlo", "fig5-bench", "--runs", "3", "--seed", "1"][..], extra].concat());
    for (spec, needle) in [
        ("3/3", "K must be below N"),
        ("-1/2", "K must be a whole number"),
        ("1/0", "N must be at least 1"),
        ("x", "expected K/N"),
    ] {
        assert_bad_input(&mc(&["--shard", spec, "--out", p(&out)]), &["--shard", spec, needle]);
        let gm = flexarm(&["gain-map", "fig5", "--k1", "1:2:2", "--k2", "1:2:2", "--shard", spec, "--out", p(&out)]);
        assert_bad_input(&gm, &["--shard", needle]);
    }
    assert_bad_input(&mc(&["--shard", "auto", "--out", p(&out)]), &["--shard auto", "no scheduler variables"]);
    let o = flexarm_env(
        &["montecarlo", "fig5-bench", "--runs", "3", "--seed", "1", "--shard", "auto", "--out", p(&out)],
        &[("JOB_COMPLETION_INDEX", "1")],
    );
    assert_bad_input(&o, &["FLEXARM_SHARD_COUNT is not set"]);
    let o = flexarm_env(
        &["montecarlo", "fig5-bench", "--runs", "3", "--seed", "1", "--shard", "auto", "--out", p(&out)],
        &[
            ("SLURM_ARRAY_TASK_ID", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "2"),
            ("AWS_BATCH_JOB_ARRAY_INDEX", "0"),
            ("AWS_BATCH_JOB_ARRAY_SIZE", "2"),
        ],
    );
    assert_bad_input(&o, &["disagree"]);
    assert_bad_input(&mc(&["--shard", "0/2"]), &["--shard", "--out"]);
    assert_bad_input(&mc(&["--threads", "0"]), &["--threads", "zero"]);
    assert_bad_input(&mc(&["--spread", "1.5"]), &["--spread", "[0, 1)"]);
    assert!(!out.exists(), "nothing written for bad input");
}

#[test]
fn cli_shard_auto_reads_the_slurm_array_variables_and_resumes() {
    let dir = scratch_dir("cli-auto");
    let out = dir.join("task.csv");
    let args = ["montecarlo", "fig5-bench", "--runs", "9", "--seed", "4", "--shard", "auto", "--out", p(&out)];
    let env = [("SLURM_ARRAY_TASK_ID", "12"), ("SLURM_ARRAY_TASK_MIN", "10"), ("SLURM_ARRAY_TASK_COUNT", "3")];
    let o = flexarm_env(&args, &env);
    assert!(o.status.success(), "{}", stderr(&o));
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(study::manifest_path(&out)).unwrap()).unwrap();
    assert_eq!(manifest["shard"], serde_json::json!({"index": 2, "count": 3}));
    assert_eq!((manifest["items"].as_u64(), manifest["rows"].as_u64()), (Some(9), Some(3)));
    let csv = std::fs::read_to_string(&out).unwrap();
    let indices: Vec<&str> = csv.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(indices, ["2", "5", "8"]);
    // Complete: a re-run leaves the file alone; --force redoes it.
    let before = std::fs::metadata(&out).unwrap().modified().unwrap();
    let o = flexarm_env(&args, &env);
    assert!(o.status.success() && stderr(&o).contains("is complete"), "{}", stderr(&o));
    assert_eq!(std::fs::metadata(&out).unwrap().modified().unwrap(), before);
    // Killed part-way: no manifest, half a file; the re-run redoes it from scratch.
    std::fs::remove_file(study::manifest_path(&out)).unwrap();
    std::fs::write(&out, &csv[..csv.len() / 2]).unwrap();
    let o = flexarm_env(&args, &env);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), csv);
    let o = flexarm_env(&[&args[..], &["--force"]].concat(), &env);
    assert!(o.status.success() && !stderr(&o).contains("is complete"), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(&out).unwrap(), csv);
}

#[test]
fn cli_merge_refuses_other_studies_and_incomplete_sets_with_exit_2() {
    let dir = scratch_dir("cli-merge");
    let shard = |seed: &str, k: usize, tag: &str| {
        let f = dir.join(format!("{tag}-{k}.csv"));
        let o = flexarm(&[
            "montecarlo",
            "fig5-bench",
            "--runs",
            "6",
            "--seed",
            seed,
            "--shard",
            &format!("{k}/3"),
            "--out",
            p(&f),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        f
    };
    let a: Vec<PathBuf> = (0..3).map(|k| shard("1", k, "a")).collect();
    let b = shard("2", 1, "b");
    let out = dir.join("merged.csv");
    let merge = |files: &[&PathBuf]| {
        let mut args = vec!["merge", p(&out)];
        args.extend(files.iter().map(|f| p(f)));
        flexarm(&args)
    };
    assert_bad_input(&merge(&[&a[0], &b, &a[2]]), &["different studies", "--seed 1 vs 2"]);
    assert!(!out.exists(), "a refused merge leaves no output");
    assert_bad_input(&merge(&[&a[0], &a[2]]), &["shard 1/3 missing"]);
    assert_bad_input(&merge(&[&a[0], &a[1], &a[1], &a[2]]), &["given twice"]);
    let csv = std::fs::read_to_string(&a[1]).unwrap();
    std::fs::write(&a[1], &csv[..csv.len() - 3]).unwrap();
    assert_bad_input(&merge(&[&a[0], &a[1], &a[2]]), &["cut off"]);
    std::fs::write(&a[1], csv).unwrap();
    let o = merge(&[&a[0], &a[1], &a[2]]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_bad_input(&flexarm(&["merge", p(&out)]), &["SHARD_FILES"]);
}
