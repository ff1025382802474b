//! `haptic`: replay recorded contact scenarios through haptic's filters (see `haptic --help`).

use std::process::ExitCode;

fn main() -> ExitCode {
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    match haptic_cli::run(std::env::args_os(), &mut std::io::stdin(), &mut out) {
        Ok(()) => ExitCode::SUCCESS,
        Err(f) if f.status == 1 => {
            eprintln!("haptic: error: {}", f.message);
            ExitCode::FAILURE
        }
        Err(f) => {
            // clap's usage, help and version texts.
            let text = f.message.trim_end();
            if f.status == 0 {
                println!("{text}");
            } else {
                eprintln!("{text}");
            }
            ExitCode::from(f.status)
        }
    }
}
