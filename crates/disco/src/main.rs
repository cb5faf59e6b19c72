//! `disco`: the command-line program. It parses arguments and dispatches to the libraries.

mod cmd_bench;
mod cmd_fabric;

use std::path::PathBuf;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "disco", version, about = "2D distinct element experiments on disc assemblies")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Time C cycles of a dense sample of N discs.
    Bench {
        #[arg(long, default_value_t = 1000)]
        discs: usize,
        #[arg(long, default_value_t = 20_000)]
        cycles: u64,
        /// Rayon threads inside the scene (results are bit-identical for any count).
        #[arg(long, default_value_t = 1)]
        threads: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long, value_enum, default_value = "table")]
        format: cmd_bench::Format,
    },
    /// Fabric and contact-force anisotropy of a CSV of contact vectors (nx,ny,fn,ft,l[,nz]).
    Fabric {
        #[arg(long)]
        contacts: PathBuf,
        #[arg(long, default_value_t = 36)]
        bins: usize,
        #[arg(long, value_enum, default_value = "table")]
        format: cmd_fabric::Format,
    },
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Bench { discs, cycles, threads, seed, format } => {
            cmd_bench::run(discs, cycles, threads, seed, format)
        }
        Cmd::Fabric { contacts, bins, format } => cmd_fabric::run(&contacts, bins, format),
    }
}
