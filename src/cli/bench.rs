//! `pantilt bench`.

use std::sync::Arc;

use anyhow::Result;

use super::args::Bench;
use super::env::Env;

pub fn run(b: Bench, env: &Env) -> Result<()> {
    let gpu = if b.no_gpu {
        None
    } else {
        match pantilt::Gpu::new(&env.gpu) {
            Ok(g) => Some(Arc::new(g)),
            Err(e) => {
                eprintln!("pantilt bench: no GPU stages: {}", e.chain());
                None
            }
        }
    };
    eprintln!(
        "pantilt bench: {} samples, median of {} runs, {} threads",
        b.samples,
        b.runs,
        rayon::current_num_threads()
    );
    let rows = pantilt::bench::run(b.samples, b.runs, gpu, &mut |line| eprintln!("  {line}"))?;
    println!("{}", pantilt::bench::table(&rows));
    Ok(())
}
