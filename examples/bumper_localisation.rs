//! A robot with a bumper in a known floor plan: a 30 x 20 room with three boxes. It does not
//! know where it is; it is commanded to drive in long straight pushes, is stopped by whatever
//! it meets, and feels with its bumper which sides touch something. A `HistogramFilter` on
//! the map (commanded moves, walls felt at the boxes too) keeps the belief. The picture of the
//! final belief over the floor plan is `bumper.png` in `--out`.
//!
//! `cargo run --release --example bumper_localisation`

use std::error::Error as StdError;
use std::path::PathBuf;

use clap::Parser;
use haptic::prelude::*;
use plotters::prelude::*;

mod support;
use support::figure::{Figure, Mark, Panel};

#[derive(Parser)]
struct Args {
    /// Random seed of the bumper's readings.
    #[arg(long, default_value_t = 3)]
    seed: u64,
    /// Folder for the picture.
    #[arg(long, default_value = "out/bumper")]
    out: PathBuf,
}

fn main() -> Result<(), Box<dyn StdError>> {
    let args = Args::parse();
    let grid = Grid2::new(30, 20)?;
    let boxes = [
        (Cell::new(8, 4), Cell::new(11, 9)),
        (Cell::new(19, 12), Cell::new(24, 14)),
        (Cell::new(4, 15), Cell::new(5, 19)),
    ];
    let map = GridMap::from_boxes(grid, &boxes)?;
    // The bumper feels a touched side 90% of the time and an open one 3% of the time.
    let bumper = ContactSensor::new(0, 0.9, 0.03)?;
    let mut filter =
        HistogramFilter::new(GridMarginal::uniform(grid), bumper)?.with_map(map.clone())?;

    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let mut robot = Cell::new(15, 10); // the truth, which the filter never sees
    let pushes = [[-12, 0], [0, -12], [12, 0], [0, 12]].into_iter().chain([
        [-7, 0],
        [0, -5],
        [9, 0],
        [0, 9],
    ]);
    for (step, push) in pushes.cycle().take(24).enumerate() {
        // Commanded: the robot tries the push and stops at what it meets.
        robot = map.commanded_destination(robot, push);
        filter.predict(&GridMove::commanded_by(push))?;

        let mut felt = WallReadings::NONE;
        for side in Wall::all(2) {
            let touching = map.touches(robot, side);
            felt.set(side, Some(bumper.sample(touching, &mut rng)));
        }
        filter.update(&Reading::of_walls(felt))?;

        let best = filter.map_estimate();
        println!(
            "push {:2} {:>9}: most likely at {best} (p = {:.2}), entropy {:.2} nats",
            step + 1,
            format!("{push:?}"),
            filter.marginal().at(best),
            filter.entropy()
        );
    }
    println!("truly at {robot}");
    std::fs::create_dir_all(&args.out)?;
    let path = args.out.join("bumper.png");
    draw(&path, &filter.marginal(), &boxes, robot)?;
    println!("wrote {}", path.display());
    Ok(())
}

/// The belief over the floor plan on a logarithmic colour scale, the boxes filled, the true
/// cell and the most likely one marked.
fn draw(
    path: &std::path::Path,
    belief: &GridMarginal,
    boxes: &[(Cell, Cell)],
    robot: Cell,
) -> Result<(), Box<dyn StdError>> {
    const DECADES: f64 = 6.0;
    let (w, h) = (belief.grid().width() as f64, belief.grid().height() as f64);
    let f = Figure::new(path, (900, 700), "Where the bumper robot is", "")?;
    let panel = Panel::new((110, 110), 640, (0.0, w), (0.0, h));
    panel.heat(&f, (w as usize, h as usize), |x, y| {
        let p = belief.at(Cell::new(x as usize, y as usize));
        ((p.max(1e-300).log10() + DECADES) / DECADES).clamp(0.0, 1.0)
    })?;
    let (ink, grey) = (RGBColor(255, 255, 255), RGBColor(150, 150, 150));
    for &(lo, hi) in boxes {
        let a = panel.px(lo.x() as f64, (hi.y() + 1) as f64);
        let b = panel.px((hi.x() + 1) as f64, lo.y() as f64);
        f.area.draw(&Rectangle::new([a, b], grey.filled()))?;
    }
    let centre = |c: Cell| (c.x() as f64 + 0.5, c.y() as f64 + 0.5);
    let truth = Mark::Frame(ink);
    let best = Mark::Cross(RGBColor(255, 60, 60));
    panel.mark(&f, centre(robot), truth, 9)?;
    panel.mark(&f, centre(belief.map_cell()), best, 7)?;
    let axes = ("x (cells)", "y (cells)");
    panel.frame_scaled(&f, "belief after the last push", axes, 5.0, 1.0)?;
    f.colour_bar((790, 110), 427, (-DECADES, 0.0), 4, "log10 probability")?;
    let legend = [(truth, "true cell"), (best, "most likely")];
    f.legend(
        (110, 640),
        &[legend[0], legend[1], (Mark::Square(grey), "box")],
    )?;
    f.finish()
}
