//! Hello, haptic: a robot that does not know where it is, in a dark 12 x 8 room, drives along
//! the walls (odometry tells it how far it moved) and its bumpers tell it, with some noise,
//! which walls it touches. A `HistogramFilter` keeps the belief over its cell. Run it with
//! `cargo run --release --example hello`.

use haptic::prelude::*;

fn main() -> Result<(), Error> {
    let grid = Grid2::new(12, 8)?;
    // Bumpers: a touched wall is felt 90% of the time, an untouched one 5% of the time.
    let bumper = ContactSensor::new(0, 0.9, 0.05)?;
    let mut filter = HistogramFilter::new(GridMarginal::uniform(grid), bumper)?;

    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut robot = Cell::new(7, 3); // the truth, which the filter never sees
    // Left until the bumper says "wall", then down, right, up, and around again.
    let turns = [
        (Wall::X_MIN, [-1, 0]),
        (Wall::Y_MIN, [0, -1]),
        (Wall::X_MAX, [1, 0]),
        (Wall::Y_MAX, [0, 1]),
    ];
    let (mut heading, mut felt) = (0, WallReadings::NONE);
    for step in 1..=40 {
        if felt.get(turns[heading].0) == Some(true) {
            heading = (heading + 1) % turns.len();
        }
        // A robot pushing against a wall does not move, and its odometry says so.
        let mut delta = turns[heading].1;
        match grid.offset(robot, delta) {
            Some(next) => robot = next,
            None => delta = [0, 0],
        }
        filter.predict(&GridMove::by(delta))?;

        felt = WallReadings::NONE;
        for wall in Wall::all(2) {
            let touching = grid.touches(robot, wall);
            felt.set(wall, Some(bumper.sample(touching, &mut rng)));
        }
        filter.update(&Reading::of_walls(felt))?;

        let map = filter.map_estimate();
        if step % 4 == 0 {
            let (p, h) = (filter.marginal().at(map), filter.entropy());
            println!("step {step:2}: most likely at {map} (p = {p:.2}), entropy {h:.2} nats");
        }
    }
    let (map, p) = (
        filter.map_estimate(),
        filter.marginal().at(filter.map_estimate()),
    );
    if map == robot && p > 0.5 {
        println!("found: the robot is at {map} with probability {p:.2}");
    } else {
        println!("not sure yet: most likely at {map} (p = {p:.2}), truly at {robot}");
    }
    Ok(())
}
