//! The bench report's manifold sweep (`--manifold-sweep DIR`): how far the particle filter's
//! marginal is from the exact one, against the number of particles, with the motion proposal
//! and with the manifold proposal (`Proposal::manifold()`), printed as a table, written as JSON
//! lines to `DIR/manifold.jsonl` and drawn in `DIR/manifold_tv.png` and `DIR/manifold_se2.png`.
//!
//! - **Hard-contact rooms**: the held-out rooms 200 to 229 of the integration tests' table
//!   (`tests/manifold_rooms.rs`; [`HardContactRoom`]: 20-40 x 15-30 cells, a walk of 20-60
//!   one-cell moves, the four walls read after every move), read by a perfect sensor (`hard`)
//!   and by one of detection 0.95 and false alarms 0.02 (`noisy`). Each filter starts uniform
//!   with 100 to 10,000 particles (seed 7000 + room), takes the steps by `apply_step` and is
//!   scored by the total variation of its marginal from the exact histogram's
//!   (`HistogramFilter` on the same steps from the uniform prior), averaged over the rooms; a
//!   run that fails (no particle left, an error) is counted and left out of the mean. The
//!   floors are the total variation of `N` cells drawn from the exact marginal itself,
//!   independently (multinomial) and systematically, from one generator seeded by the room:
//!   the error of `N` equally weighted samples of the answer.
//! - **SE(2) bumper**: [`BumperScene::standard`], the disc robot turning against a wall; the
//!   root mean square error of the weighted mean pose (position and heading) against a run of
//!   100,000 particles with the motion proposal, over seeds 2 to 9, with 300 to 3,000
//!   particles.
//!
//! JSON lines: `{"case": "rooms", "sensor", "proposal", "particles", "mean_tv", "failed"}`
//! (`proposal` is `motion`, `manifold`, `floor_independent` or `floor_systematic`; `mean_tv`
//! is null when every run failed) and `{"case": "se2_bumper", "sensor": "bumper", "proposal",
//! "particles", "rms_position", "rms_heading", "failed"}`.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::ops::Range;
use std::path::Path;
use std::time::Instant;

use haptic::particle::dual::se2::BumperProposal;
use haptic::particle::{Multinomial, Proposal, Resampler, Systematic};
use haptic::prelude::*;
use haptic::sim::rooms::{BumperScene, HardContactRoom};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::style::RGBColor;

use super::Res;
use super::scaling::{Series, plot};
use super::support::figure::Mark;

/// The held-out rooms of the particle filter's table.
const ROOMS: Range<u64> = 200..230;
/// The filter of room `r` is seeded with `FILTER_SEEDS + r`.
const FILTER_SEEDS: u64 = 7000;
/// The numbers of particles on the rooms.
const PARTICLES: [usize; 5] = [100, 300, 1000, 3000, 10_000];
/// The numbers of particles on the SE(2) scene.
const SE2_PARTICLES: [usize; 3] = [300, 1000, 3000];
/// The seeds of the SE(2) runs.
const SE2_SEEDS: Range<u64> = 2..10;
/// The SE(2) reference: particles (motion proposal) and seed.
const SE2_REFERENCE: (usize, u64) = (100_000, 1);

/// The proposals compared, by name.
fn proposals() -> [(&'static str, Proposal); 2] {
    [
        ("motion", Proposal::Motion),
        ("manifold", Proposal::manifold()),
    ]
}

/// The sensors of the rooms, by name.
fn sensors() -> Res<[(&'static str, ContactSensor); 2]> {
    Ok([
        ("hard", ContactSensor::perfect(0)),
        ("noisy", ContactSensor::new(0, 0.95, 0.02)?),
    ])
}

/// One point of the room sweep: the mean total variation over the rooms (`None` when every
/// run failed) and the number of failed runs.
struct TvRow {
    sensor: &'static str,
    proposal: &'static str,
    particles: usize,
    mean_tv: Option<f64>,
    failed: usize,
}

/// One point of the SE(2) sweep: root mean square errors against the reference (metres,
/// radians) over the runs that did not fail.
struct Se2Row {
    proposal: &'static str,
    particles: usize,
    rms: Option<(f64, f64)>,
    failed: usize,
}

/// A room of the sweep, its seed and its exact marginal.
struct Case {
    seed: u64,
    room: HardContactRoom,
    exact: Vec<f64>,
}

/// Runs the sweep, prints its table and writes its JSON lines and pictures into `dir`.
pub fn run(dir: &Path) -> Res {
    std::fs::create_dir_all(dir)?;
    let t = Instant::now();
    let rooms = ROOMS.count() as u64;
    let runs = 2 * PARTICLES.len() as u64 * 2 * rooms;
    let se2_runs = 1 + SE2_PARTICLES.len() as u64 * 2 * SE2_SEEDS.count() as u64;
    let bar = ProgressBar::new(runs + se2_runs).with_style(ProgressStyle::with_template(
        "manifold sweep {bar:30} {pos}/{len} runs {msg} ({elapsed})",
    )?);
    let tv = tv_sweep(&bar)?;
    let (se2, reference_error) = se2_sweep(&bar)?;
    bar.finish_and_clear();
    print_tables(&tv, &se2, reference_error);
    write_json(&dir.join("manifold.jsonl"), &tv, &se2)?;
    draw_tv(&dir.join("manifold_tv.png"), &tv)?;
    draw_se2(&dir.join("manifold_se2.png"), &se2)?;
    println!(
        "\nmanifold sweep: {:.1} s, written to {}",
        t.elapsed().as_secs_f64(),
        dir.display()
    );
    Ok(())
}

/// The exact marginal of a room's steps from the uniform prior: the histogram filter.
fn exact(room: &HardContactRoom, sensor: ContactSensor) -> Res<Vec<f64>> {
    let mut f = HistogramFilter::new(GridMarginal::uniform(room.grid), sensor)?;
    for s in &room.steps {
        f.apply_step(s, sensor)?;
    }
    Ok(f.marginal().mass().to_vec())
}

/// Half the L1 distance between two distributions on the same cells.
fn total_variation(a: &[f64], b: &[f64]) -> f64 {
    0.5 * a.iter().zip(b).map(|(a, b)| (a - b).abs()).sum::<f64>()
}

/// The total variation of a filter of `particles` particles (uniform start, seed `seed`)
/// from the exact marginal after the room's steps; `None` if a step fails.
fn tv(
    case: &Case,
    sensor: ContactSensor,
    particles: usize,
    proposal: Proposal,
    seed: u64,
) -> Res<Option<f64>> {
    let mut f = case.room.particle_filter(particles, proposal, seed)?;
    for s in &case.room.steps {
        if f.apply_step(s, sensor).is_err() {
            return Ok(None);
        }
    }
    Ok(Some(total_variation(f.marginal().mass(), &case.exact)))
}

/// The total variation from the exact marginal of `n` cells drawn from it, independently and
/// systematically, from one generator seeded with the room's seed (in that order).
fn floors(case: &Case, n: usize) -> [f64; 2] {
    let mut rng = ChaCha8Rng::seed_from_u64(case.seed);
    let mut cells = Vec::new();
    [0, 1].map(|k| {
        if k == 0 {
            Multinomial.resample(&case.exact, n, &mut rng, &mut cells);
        } else {
            Systematic.resample(&case.exact, n, &mut rng, &mut cells);
        }
        let mut m = vec![0.0; case.exact.len()];
        cells.iter().for_each(|&i| m[i] += 1.0 / n as f64);
        total_variation(&m, &case.exact)
    })
}

/// The mean total variation over the rooms of filters of `n` particles (room `r` seeded with
/// `FILTER_SEEDS + r`; `None` when every run failed), and the number of failed runs.
fn mean_tv(
    cases: &[Case],
    sensor: ContactSensor,
    n: usize,
    proposal: Proposal,
    bar: &ProgressBar,
) -> Res<(Option<f64>, usize)> {
    let (mut sum, mut count, mut failed) = (0.0, 0usize, 0usize);
    for c in cases {
        match tv(c, sensor, n, proposal, FILTER_SEEDS + c.seed)? {
            Some(t) => (sum, count) = (sum + t, count + 1),
            None => failed += 1,
        }
        bar.inc(1);
    }
    Ok(((count > 0).then(|| sum / count as f64), failed))
}

/// Every room, sensor, number of particles and proposal, and the floors.
fn tv_sweep(bar: &ProgressBar) -> Res<Vec<TvRow>> {
    let mut rows = Vec::new();
    for (sensor_name, sensor) in sensors()? {
        let cases = ROOMS
            .map(|seed| {
                let room = HardContactRoom::generate(seed, sensor);
                let exact = exact(&room, sensor)?;
                Ok(Case { seed, room, exact })
            })
            .collect::<Res<Vec<_>>>()?;
        for n in PARTICLES {
            let floor = cases.iter().fold([0.0; 2], |acc, c| {
                let f = floors(c, n);
                [acc[0] + f[0], acc[1] + f[1]]
            });
            for (k, name) in ["floor_independent", "floor_systematic"]
                .into_iter()
                .enumerate()
            {
                rows.push(TvRow {
                    sensor: sensor_name,
                    proposal: name,
                    particles: n,
                    mean_tv: Some(floor[k] / cases.len() as f64),
                    failed: 0,
                });
            }
            for (name, proposal) in proposals() {
                bar.set_message(format!("{sensor_name} {n} {name}"));
                let (mean_tv, failed) = mean_tv(&cases, sensor, n, proposal, bar)?;
                rows.push(TvRow {
                    sensor: sensor_name,
                    proposal: name,
                    particles: n,
                    mean_tv,
                    failed,
                });
            }
        }
    }
    Ok(rows)
}

/// A filter of `n` particles from the scene's prior (seed `seed`) on a frame of 10 cm cells.
fn se2_filter(
    scene: &BumperScene,
    n: usize,
    seed: u64,
) -> Res<ParticleFilter<Isometry2, ChaCha8Rng>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let particles = scene.prior(n, &mut rng);
    let frame = GridFrame::new(Grid2::new(40, 30)?, 0.1, Point2::origin())?;
    let config = ParticleConfig {
        particles: n,
        bounds: Some(scene.bounds()),
        ..ParticleConfig::default()
    };
    Ok(ParticleFilter::from_particles(
        frame, particles, config, rng,
    )?)
}

/// The filter through the scene's steps and the truth's noiseless bumper readings: the noisy
/// turns through the world, then the reading weighed by the likelihood (motion proposal) or
/// drawn on the contact manifold within the particles' window (manifold proposal). The
/// weighted mean pose at the end, and the truth's pose.
fn se2_steps(
    scene: &BumperScene,
    pf: &mut ParticleFilter<Isometry2, ChaCha8Rng>,
    manifold: bool,
) -> haptic::core::Result<(Isometry2, Isometry2)> {
    let (w, b, radius, mut truth) = (&scene.world, scene.bumper, scene.radius, scene.start);
    for &step in &scene.steps {
        truth = w.move_pose_until_blocked(&truth, &step, radius)?;
        pf.predict_with(|r, p| {
            w.move_pose_until_blocked(&p, &scene.noisy(&step, r), radius)
                .unwrap_or(p)
        })?;
        let felt = w.pose_bumper_expected(&truth, radius, b.reach()).map(Some);
        if manifold {
            // After a successful step some particle has weight.
            let Some((lo, hi)) = pf.position_box() else {
                return Err(haptic::core::Error::ZeroEvidence {
                    during: haptic::core::EvidenceSource::Motion,
                });
            };
            let reading = BumperProposal::new(w, radius, b, felt)?.with_window(lo, hi)?;
            pf.update_with_proposal(&reading, Proposal::manifold())?;
        } else {
            pf.update_log_likelihood(&w.pose_bumper_log_likelihood(radius, b, felt))?;
        }
    }
    Ok((pf.moments().0, truth))
}

/// Position and heading distance between two poses.
fn errors(a: &Isometry2, b: &Isometry2) -> (f64, f64) {
    let d = (a.translation.vector - b.translation.vector).norm();
    (d, wrap_angle(heading(a) - heading(b)).abs())
}

/// The reference run, then every number of particles and proposal over the seeds; also the
/// reference's position and heading error against the truth.
fn se2_sweep(bar: &ProgressBar) -> Res<(Vec<Se2Row>, (f64, f64))> {
    let scene = BumperScene::standard();
    bar.set_message("SE(2) reference");
    let (n, seed) = SE2_REFERENCE;
    let (reference, truth) = se2_steps(&scene, &mut se2_filter(&scene, n, seed)?, false)?;
    bar.inc(1);
    let mut rows = Vec::new();
    for n in SE2_PARTICLES {
        for (name, manifold) in [("motion", false), ("manifold", true)] {
            bar.set_message(format!("SE(2) {n} {name}"));
            let (mut sums, mut count, mut failed) = ([0.0; 2], 0usize, 0usize);
            for seed in SE2_SEEDS {
                match se2_steps(&scene, &mut se2_filter(&scene, n, seed)?, manifold) {
                    Ok((mean, _)) => {
                        let (d, h) = errors(&mean, &reference);
                        sums = [sums[0] + d * d, sums[1] + h * h];
                        count += 1;
                    }
                    Err(_) => failed += 1,
                }
                bar.inc(1);
            }
            let rms = (count > 0).then(|| sums.map(|s| (s / count as f64).sqrt()));
            rows.push(Se2Row {
                proposal: name,
                particles: n,
                rms: rms.map(|r| (r[0], r[1])),
                failed,
            });
        }
    }
    Ok((rows, errors(&reference, &truth)))
}

/// A value to four decimals, or `-`.
fn four(v: Option<f64>) -> String {
    v.map_or("-".into(), |v| format!("{v:.4}"))
}

/// The tables: mean total variation per sensor, particles and proposal with the floors, then
/// the SE(2) errors.
fn print_tables(tv: &[TvRow], se2: &[Se2Row], (rd, rh): (f64, f64)) {
    println!("\nmanifold sweep: mean total variation from the exact marginal, rooms 200-229");
    println!(
        "{:<6} {:>9} {:>10} {:>7} {:>10} {:>7} {:>12} {:>12}",
        "sensor",
        "particles",
        "motion",
        "failed",
        "manifold",
        "failed",
        "floor (iid)",
        "floor (sys)"
    );
    let find = |s: &str, n: usize, p: &str| {
        tv.iter()
            .find(|r| r.sensor == s && r.particles == n && r.proposal == p)
    };
    for s in ["hard", "noisy"] {
        for n in PARTICLES {
            let [mo, ma, fi, fs] = [
                "motion",
                "manifold",
                "floor_independent",
                "floor_systematic",
            ]
            .map(|p| find(s, n, p));
            let failed = |r: Option<&TvRow>| r.map_or(0, |r| r.failed);
            println!(
                "{s:<6} {n:>9} {:>10} {:>7} {:>10} {:>7} {:>12} {:>12}",
                four(mo.and_then(|r| r.mean_tv)),
                failed(mo),
                four(ma.and_then(|r| r.mean_tv)),
                failed(ma),
                four(fi.and_then(|r| r.mean_tv)),
                four(fs.and_then(|r| r.mean_tv)),
            );
        }
    }
    println!(
        "\nSE(2) bumper: RMS error of the mean pose against 100,000 motion particles, seeds 2-9"
    );
    println!("reference against the truth: {rd:.4} m, {rh:.4} rad");
    println!(
        "{:<9} {:>9} {:>13} {:>13} {:>7}",
        "proposal", "particles", "position (m)", "heading (rad)", "failed"
    );
    for r in se2 {
        println!(
            "{:<9} {:>9} {:>13} {:>13} {:>7}",
            r.proposal,
            r.particles,
            four(r.rms.map(|r| r.0)),
            four(r.rms.map(|r| r.1)),
            r.failed
        );
    }
}

/// One JSON object per line: the room rows, then the SE(2) rows.
fn write_json(path: &Path, tv: &[TvRow], se2: &[Se2Row]) -> Res {
    let mut out = BufWriter::new(File::create(path)?);
    for r in tv {
        let line = serde_json::json!({
            "case": "rooms", "sensor": r.sensor, "proposal": r.proposal,
            "particles": r.particles, "mean_tv": r.mean_tv, "failed": r.failed,
        });
        writeln!(out, "{line}")?;
    }
    for r in se2 {
        let line = serde_json::json!({
            "case": "se2_bumper", "sensor": "bumper", "proposal": r.proposal,
            "particles": r.particles, "rms_position": r.rms.map(|r| r.0),
            "rms_heading": r.rms.map(|r| r.1), "failed": r.failed,
        });
        writeln!(out, "{line}")?;
    }
    out.flush()?;
    Ok(())
}

/// The marker of a proposal (or floor): one shape each, in both pictures.
fn proposal_mark(proposal: &str, colour: RGBColor) -> Mark {
    match proposal {
        "motion" => Mark::Circle(colour),
        "manifold" => Mark::Triangle(colour),
        _ => Mark::Cross(colour),
    }
}

/// The colour of a sensor: one each, in both pictures.
fn sensor_colour(sensor: &str) -> RGBColor {
    super::support::colour(match sensor {
        "hard" => 0.5,
        "noisy" => 0.85,
        _ => 0.7,
    })
}

/// Mean total variation against particles on log10 axes: both proposals and the systematic
/// floor, per sensor.
fn draw_tv(path: &Path, tv: &[TvRow]) -> Res {
    let mut series = Vec::new();
    for (proposal, label) in [
        ("motion", "motion proposal"),
        ("manifold", "manifold proposal"),
        ("floor_systematic", "systematic floor"),
    ] {
        for sensor in ["hard", "noisy"] {
            let points = tv
                .iter()
                .filter(|r| r.sensor == sensor && r.proposal == proposal)
                .filter_map(|r| r.mean_tv.map(|t| ((r.particles as f64).log10(), t.log10())))
                .collect();
            series.push(Series {
                mark: proposal_mark(proposal, sensor_colour(sensor)),
                label: format!("{label}, {sensor} contact"),
                points,
            });
        }
    }
    plot(
        path,
        "Particle marginal against the exact one, 30 rooms",
        ("particles (log10)", "mean total variation (log10)"),
        &series,
        2,
    )
}

/// RMS position error against particles on log10 axes, both proposals, on the SE(2) scene.
fn draw_se2(path: &Path, se2: &[Se2Row]) -> Res {
    let series: Vec<Series> = ["motion", "manifold"]
        .into_iter()
        .map(|proposal| Series {
            mark: proposal_mark(proposal, sensor_colour("bumper")),
            label: format!("{proposal} proposal"),
            points: se2
                .iter()
                .filter(|r| r.proposal == proposal)
                .filter_map(|r| r.rms.map(|e| ((r.particles as f64).log10(), e.0.log10())))
                .collect(),
        })
        .collect();
    plot(
        path,
        "SE(2) bumper: error against 100,000 particles",
        ("particles (log10)", "RMS position error, m (log10)"),
        &series,
        2,
    )
}
