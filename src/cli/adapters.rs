//! `pantilt adapters`.

use anyhow::Result;
use pantilt::{Backend, BackendKind};

use super::env::Env;

pub fn run(env: &Env) -> Result<()> {
    let list = pantilt::adapter_list(&env.gpu);
    if list.is_empty() {
        println!("no GPU adapters found");
    }
    for a in &list {
        println!("adapter: {a}");
    }
    match Backend::open(BackendKind::Gpu, &env.gpu, env.cpu_kernel) {
        Ok(b) => println!("--backend gpu uses: {}", b.describe()),
        Err(e) => println!("--backend gpu: {}", e.chain()),
    }
    let auto = Backend::open(BackendKind::Auto, &env.gpu, env.cpu_kernel)?;
    println!("--backend auto uses: {}", auto.describe());
    if let Some(note) = auto.note() {
        println!("  ({note})");
    }
    Ok(())
}
