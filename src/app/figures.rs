//! `adaptmc figures`: the paper's Figures 1 to 9 from adaptmc's own flights, as PNG and SVG.

use anyhow::{Context, Result};

use super::Exit;
use crate::cli::FiguresArgs;
use adaptmc::plot::paper::{self, FIGURES};

pub fn run(args: &FiguresArgs) -> Result<Exit> {
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating the figures directory {}", args.out.display()))?;
    let flown = paper::fly_all();
    println!(
        "the paper's figures at td = {:.0} ms ({} rad step, {} s at dt = {} s, RK4):",
        paper::DELAY_S * 1e3,
        paper::STEP_RAD,
        paper::DURATION_S,
        paper::DT_S
    );
    for spec in &FIGURES {
        let flight = flown
            .iter()
            .find(|f| f.preset == spec.preset)
            .expect("every figure's controller is flown");
        let figure = paper::figure(spec, flight);
        for ext in ["png", "svg"] {
            let path = args.out.join(format!("{}.{ext}", spec.stem()));
            figure.write(&path)?;
        }
        println!(
            "  {}.{{png,svg}}  {}",
            args.out.join(spec.stem()).display(),
            spec.title
        );
    }
    Ok(Exit::Ok)
}
