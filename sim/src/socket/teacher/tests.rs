use super::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The standard task, built once (its likelihood tables take a while unoptimised).
fn task() -> &'static SocketTask {
    static TASK: std::sync::OnceLock<SocketTask> = std::sync::OnceLock::new();
    TASK.get_or_init(|| SocketTask::standard().unwrap())
}

/// An episode with the teacher's raw commands (before the contact rule) and the inputs
/// it chose them on.
type Recorded = (
    SocketEpisode,
    Vec<(BeliefFeatures<3>, Touch, Vector3)>,
    Vec<Vector3>,
);

fn record(
    teacher: &mut SocketTeacher,
    task: &SocketTask,
    start: &SocketStart,
    config: &SocketConfig,
    rng: &mut ChaCha8Rng,
) -> Recorded {
    let (mut inputs, mut raw) = (Vec::new(), Vec::new());
    let ep = run_search(
        task,
        start,
        &mut |b, t, d, r| {
            inputs.push((*b, *t, *d));
            let v = teacher.act(b, t, d, r)?;
            raw.push(v);
            Ok(v)
        },
        config,
        rng,
    )
    .unwrap();
    (ep, inputs, raw)
}

#[test]
fn socket_teacher_panel_is_mixed() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let panel = SocketTeacher::panel(&mut rng);
    assert_eq!(panel.len(), 10);
    let count = |s| panel.iter().filter(|t| t.style() == s).count();
    assert_eq!(
        [
            count(SocketStyle::TopEdge),
            count(SocketStyle::Corner),
            count(SocketStyle::Direct),
            count(SocketStyle::Poor)
        ],
        [3, 3, 2, 2]
    );
    // Habits differ between teachers of one style.
    assert_ne!(panel[0].habits, panel[1].habits);
    for t in &panel {
        let h = &t.habits;
        assert!((0.01..=0.02).contains(&h.air_speed) && (0.01..=0.02).contains(&h.wall_speed));
    }
}

#[test]
fn socket_teacher_demonstrations_are_reproducible() {
    let task = task();
    let config = SocketConfig {
        max_steps: 30,
        ..SocketConfig::default()
    };
    let start = SocketStart::grid(task, 3, 10, 5)[17];
    let run = |seed| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut panel = SocketTeacher::panel(&mut rng);
        let poor = panel.last_mut().unwrap();
        poor.demonstrate(task, &start, &config, &mut rng).unwrap()
    };
    let (a, b, c) = (run(5), run(5), run(6));
    assert_eq!(a, b);
    assert_ne!(a.commands, c.commands);
}

#[test]
fn socket_teacher_commands_are_finite_and_nonzero() {
    let task = task();
    let config = SocketConfig {
        max_steps: 100,
        ..SocketConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let starts = SocketStart::grid(task, 3, 10, 5);
    for (k, style) in [SocketStyle::Poor, SocketStyle::Direct]
        .into_iter()
        .enumerate()
    {
        let mut teacher = SocketTeacher::new(style, &mut rng);
        teacher.begin(task, &mut rng);
        let (ep, _, raw) = record(&mut teacher, task, &starts[40 + 70 * k], &config, &mut rng);
        assert_eq!(raw.len(), ep.steps);
        for v in raw.iter().chain(&ep.commands) {
            assert!(v.iter().all(|x| x.is_finite()) && v.norm() > 1e-4, "{v:?}");
            // At most 2 cm along the wall or through the air (with a push into the wall).
            assert!(v.norm() <= 0.03, "{v:?}");
        }
    }
}

#[test]
fn socket_teacher_demonstrations_give_tuples() {
    let task = task();
    let config = SocketConfig {
        max_steps: 40,
        ..SocketConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let mut teacher = SocketTeacher::new(SocketStyle::TopEdge, &mut rng);
    let ep = teacher
        .demonstrate(task, &SocketStart::right(task), &config, &mut rng)
        .unwrap();
    let tuples: Vec<_> = ep.tuples().collect();
    assert_eq!(tuples.len(), ep.steps);
    assert!(ep.steps > 30);
    for ((dir, f), g) in tuples.iter().zip(&ep.features) {
        assert!((dir.norm() - 1.0).abs() < 1e-9);
        assert_eq!(f, g);
    }
    // Forward to the wall first, then along it.
    assert!(tuples[0].0.x > 0.8);
    assert!(ep.first_contact.is_some());
}

#[test]
fn socket_teacher_commands_do_not_depend_on_the_truth() {
    let task = task();
    let config = SocketConfig {
        max_steps: 45,
        ..SocketConfig::default()
    };
    // From two true starts with the same prior, the same seed gives the same commands
    // until what the plug feels differs.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let teacher = SocketTeacher::new(SocketStyle::Direct, &mut rng);
    let runs: Vec<Recorded> = [SocketStart::center(task), SocketStart::left(task)]
        .iter()
        .map(|start| {
            let mut t = teacher.clone();
            let mut r = ChaCha8Rng::seed_from_u64(12);
            t.begin(task, &mut r);
            record(&mut t, task, start, &config, &mut r)
        })
        .collect();
    let (a, b) = (&runs[0], &runs[1]);
    assert_ne!(a.0.path, b.0.path);
    let same =
        a.0.touches
            .iter()
            .zip(&b.0.touches)
            .take_while(|(x, y)| x == y)
            .count();
    // Through the approach and the first moves on the wall.
    assert!(same > 25, "{same}");
    let n = same.min(a.2.len()).min(b.2.len());
    assert_eq!(a.2[..n], b.2[..n]);
    // The same inputs, up to the rounding of displacements measured at different places.
    for ((fa, ta, da), (fb, tb, db)) in a.1[..n].iter().zip(&b.1[..n]) {
        assert_eq!((fa.map, ta), (fb.map, tb));
        assert!((fa.entropy - fb.entropy).abs() < 1e-9 && (da - db).norm() < 1e-9);
    }
    // The commands are a function of the inputs, the memory and the generator: replaying
    // the inputs of a search into the same teacher gives its commands, with no world.
    let mut t = teacher.clone();
    let mut r = ChaCha8Rng::seed_from_u64(12);
    t.begin(task, &mut r);
    r.next_u64(); // the episode's seed of its measurement noise
    r.next_u64(); // and of the ties of its most likely cell
    for ((belief, touch, direction), v) in b.1.iter().zip(&b.2) {
        assert_eq!(t.act(belief, touch, direction, &mut r).unwrap(), *v);
    }
}

#[test]
fn socket_teacher_rejects_bad_inputs() {
    let task = task();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut teacher = SocketTeacher::new(SocketStyle::Corner, &mut rng);
    let belief = BeliefFeatures {
        map: haptic_core::Point3::new(-0.4, 0.0, 0.1),
        entropy: -4.6,
    };
    let touch = Touch::default();
    let zero = Vector3::zeros();
    // Before a task is given.
    assert!(teacher.act(&belief, &touch, &zero, &mut rng).is_err());
    teacher.begin(task, &mut rng);
    let v = teacher.act(&belief, &touch, &zero, &mut rng).unwrap();
    assert!(v.x > 0.0);
    let bad = BeliefFeatures {
        entropy: f64::NAN,
        ..belief
    };
    assert!(teacher.act(&bad, &touch, &zero, &mut rng).is_err());
    let inf = Vector3::new(f64::INFINITY, 0.0, 0.0);
    assert!(teacher.act(&belief, &touch, &inf, &mut rng).is_err());
    let none = SocketConfig {
        max_steps: 0,
        ..SocketConfig::default()
    };
    let start = SocketStart::center(task);
    assert!(teacher.demonstrate(task, &start, &none, &mut rng).is_err());
    let outside = SocketStart {
        truth: haptic_core::Point3::new(-0.1, 0.0, 0.1),
        believed: None,
    };
    let config = SocketConfig::default();
    assert!(
        teacher
            .demonstrate(task, &outside, &config, &mut rng)
            .is_err()
    );
}

/// Every style finds the socket from the centre of the start region (in front of the
/// socket's column, 10 cm above it): measured 12 of 12 seeds for the careful styles and 11
/// of 12 for the poor one; asserted at 10 and 8.
#[test]
#[cfg_attr(
    debug_assertions,
    ignore = "whole searches, slow unoptimised: run with --release"
)]
fn socket_teacher_each_style_reaches_the_socket_from_the_centre() {
    let task = task();
    let config = SocketConfig::default();
    let start = SocketStart::center(task);
    for style in [
        SocketStyle::TopEdge,
        SocketStyle::Corner,
        SocketStyle::Direct,
        SocketStyle::Poor,
    ] {
        let reached = (0..12)
            .filter(|&seed| {
                let mut rng = ChaCha8Rng::seed_from_u64(100 + seed);
                let mut t = SocketTeacher::new(style, &mut rng);
                t.demonstrate(task, &start, &config, &mut rng)
                    .unwrap()
                    .reached
            })
            .count();
        let least = if style == SocketStyle::Poor { 8 } else { 10 };
        assert!(reached >= least, "{style:?}: {reached} of 12");
    }
}

/// One panel's searches over the thesis's 150 starts, 15 per teacher: per teacher its style,
/// searches that found the socket, mean path (metres) and steps; printed as it goes.
fn panel_rows(seed: u64) -> Vec<(SocketStyle, usize, f64, usize)> {
    let task = task();
    let starts = SocketStart::grid(task, 3, 10, 5);
    let config = SocketConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut panel = SocketTeacher::panel(&mut rng);
    let t0 = std::time::Instant::now();
    let mut rows = Vec::new();
    for (i, teacher) in panel.iter_mut().enumerate() {
        let eps: Vec<SocketEpisode> = (0..15)
            .map(|k| {
                teacher
                    .demonstrate(task, &starts[i + 10 * k], &config, &mut rng)
                    .unwrap()
            })
            .collect();
        let reached = eps.iter().filter(|e| e.reached).count();
        let path = eps.iter().map(|e| e.distance).sum::<f64>() / 15.0;
        let steps = eps.iter().map(|e| e.steps).sum::<usize>();
        println!(
            "teacher {i} {:?}: reached {reached}/15, mean path {path:.2} m, mean steps {:.0}",
            teacher.style(),
            steps as f64 / 15.0
        );
        rows.push((teacher.style(), reached, path, steps));
    }
    let reached: usize = rows.iter().map(|r| r.1).sum();
    let steps: usize = rows.iter().map(|r| r.3).sum();
    println!(
        "panel (seed {seed}): reached {reached}/150, {steps} steps, {:.1} s",
        t0.elapsed().as_secs_f64()
    );
    rows
}

/// The numbers of the module docs: the panel over the thesis's 150 starts, 15 per
/// teacher. `SEED=n` picks another panel seed, `SEEDS=1,2,3` several; each must find the
/// socket in at least 95% of the searches, every careful teacher in 13 of its 15 at least,
/// and the poor teachers, in 10 at least, with the two longest mean paths.
#[test]
#[ignore = "a measurement, about 10 s a panel in release: cargo test --release -p haptic-sim \
            --lib socket_teacher_panel_numbers -- --ignored --nocapture"]
fn socket_teacher_panel_numbers() {
    let seeds: Vec<u64> = std::env::var("SEEDS")
        .or_else(|_| std::env::var("SEED"))
        .unwrap_or_else(|_| "1".into())
        .split(',')
        .map(|s| s.trim().parse().expect("a panel seed"))
        .collect();
    for seed in seeds {
        let rows = panel_rows(seed);
        let reached: usize = rows.iter().map(|r| r.1).sum();
        assert!(reached >= 143, "seed {seed}: {reached} of 150");
        type Row = (SocketStyle, usize, f64, usize);
        let (poor, good): (Vec<&Row>, Vec<&Row>) =
            rows.iter().partition(|r| r.0 == SocketStyle::Poor);
        let longest = good.iter().map(|r| r.2).fold(0.0, f64::max);
        for r in &good {
            assert!(
                r.1 >= 13 && (1.0..=2.5).contains(&r.2),
                "seed {seed}: {r:?}"
            );
        }
        for r in &poor {
            assert!(
                r.1 >= 10 && r.2 > longest,
                "seed {seed}: {r:?} against {longest} m"
            );
        }
    }
}

/// A teacher that pushes forward past where the wall should be, feeling nothing and not
/// moving (past an edge, against the frame behind the wall), backs off and comes again
/// towards the wall's middle, over and over, rather than pushing on.
#[test]
fn socket_teacher_backs_off_when_it_pushes_past_the_wall() {
    let task = task();
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let mut t = SocketTeacher::new(SocketStyle::Corner, &mut rng);
    t.begin(task, &mut rng);
    let zero = Vector3::zeros();
    // On the wall near its top, then nothing: it believes itself just in front of the wall.
    let on = BeliefFeatures {
        map: haptic_core::Point3::new(0.015, 0.1, 0.2),
        entropy: -5.6,
    };
    let wall = Touch {
        contact: true,
        ..Touch::default()
    };
    t.act(&on, &wall, &zero, &mut rng).unwrap();
    let off = BeliefFeatures {
        map: haptic_core::Point3::new(-0.005, 0.1, 0.2),
        ..on
    };
    let moves: Vec<Vector3> = (0..60)
        .map(|_| t.act(&off, &Touch::default(), &zero, &mut rng).unwrap())
        .collect();
    let mut run = 0;
    let mut longest = 0;
    for v in &moves {
        run = if v.x > 0.0 { run + 1 } else { 0 };
        longest = longest.max(run);
    }
    assert!(longest <= 10, "{longest} steps forward in a row");
    let back: Vec<&Vector3> = moves[30..].iter().filter(|v| v.x < 0.0).collect();
    assert!(back.len() >= 3, "{moves:?}");
    // Backing off, it moves towards the wall's middle (down and left of the belief).
    let aside: Vector3 = back.iter().copied().sum();
    assert!(aside.y < 0.0 && aside.z < 0.0, "{aside:?}");
}

/// On its way to the socket, a teacher keeps its course when the belief's most likely
/// position jumps for a step or two, follows a jump that persists, and gives the way up
/// (and searches) once it has moved well past the distance it believed at the outset.
#[test]
fn socket_teacher_holds_its_course_and_gives_up_in_time() {
    let task = task();
    let zero = Vector3::zeros();
    let wall = Touch {
        contact: true,
        ..Touch::default()
    };
    let at = |y: f64| BeliefFeatures {
        map: haptic_core::Point3::new(0.015, y, 0.0),
        entropy: -4.6,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let mut t = SocketTeacher::new(SocketStyle::Direct, &mut rng);
    t.begin(task, &mut rng);
    // The belief follows the teacher's moves from 25 cm right of the socket, but for a jump
    // to the other side at steps 3 and 4, and from step 10 on for good.
    let mut y = 0.25;
    let mut dy = Vec::new();
    for k in 0..16 {
        let shown = if k == 3 || k == 4 || k >= 10 { -y } else { y };
        let v = t.act(&at(shown), &wall, &zero, &mut rng).unwrap();
        assert_eq!(t.memory.phase, Phase::ToSocket, "step {k}: {dy:?}");
        y += v.y;
        dy.push(v.y);
    }
    // Believed after insisting for four steps.
    assert!(dy[..14].iter().all(|&d| d < 0.0), "{dy:?}");
    assert!(dy[14] > 0.0 && dy[15] > 0.0, "{dy:?}");
    // A belief that never comes nearer: given up after 1.3 times 25 cm (and a little).
    let mut t = SocketTeacher::new(SocketStyle::Direct, &mut rng);
    t.begin(task, &mut rng);
    let steps = (1..=100)
        .find(|_| {
            t.act(&at(0.25), &wall, &zero, &mut rng).unwrap();
            t.memory.phase != Phase::ToSocket
        })
        .unwrap();
    assert_eq!(t.memory.phase, Phase::Spiral);
    assert!((15..=40).contains(&steps), "{steps}");
}

/// A poor teacher's detour leaves the wall and comes back about as far, then approaches
/// the wall again.
#[test]
fn socket_teacher_detours_come_back() {
    let task = task();
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let mut t = SocketTeacher::new(SocketStyle::Poor, &mut rng);
    t.begin(task, &mut rng);
    let m = &mut t.memory;
    m.resume = Some(Progress::fresh(Phase::ToSocket));
    m.heading = Vector3::new(0.0, 0.0, 1.0);
    m.length = 6;
    m.enter(Phase::Detour);
    let belief = BeliefFeatures {
        map: haptic_core::Point3::new(-0.03, 0.0, 0.1),
        entropy: -5.0,
    };
    let zero = Vector3::zeros();
    let moves: Vec<Vector3> = (0..15)
        .map(|_| t.act(&belief, &Touch::default(), &zero, &mut rng).unwrap())
        .collect();
    assert_eq!(t.memory.phase, Phase::Approach);
    assert!(moves[14].x > 0.0, "{moves:?}");
    let out: Vector3 = moves[2..8].iter().sum();
    let net: Vector3 = moves[..14].iter().sum();
    assert!(out.z > 0.05, "{out:?}");
    assert!(net.z.abs() < 0.04, "{net:?}");
}
