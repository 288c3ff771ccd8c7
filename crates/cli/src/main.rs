//! `cairn`: plan masonry structures from irregular, unprocessed stones.
//!
//! The binary only wires the library crates together: it parses arguments and configs, loads
//! files, and writes layouts, meshes, settlement reports and MCAP run logs.

mod cmd_check;
mod cmd_plan;
mod cmd_settle;
mod cmd_stones;
mod config;
#[cfg(test)]
mod fuzz;
mod glb;
mod layout_file;
mod output;
mod progress;
mod render;
mod run_dir;
mod run_log;
mod stock;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Plan masonry structures from irregular, unprocessed stones.
#[derive(Debug, Parser)]
#[command(name = "cairn", version, about)]
struct Args {
    #[command(subcommand)]
    command: Command,
    /// No progress bar and no progress messages; warnings still go to stderr.
    #[arg(long, short, global = true)]
    quiet: bool,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long, global = true)]
    threads: Option<usize>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Plan a structure from a config file and write layout.json, structure.ply and run.mcap.
    Plan(cmd_plan::PlanArgs),
    /// Settle a planned layout with every stone free (the global check) and write settle.json.
    Settle(cmd_settle::SettleArgs),
    /// Check a planned layout on the real meshes: interpenetration, ground and boundary; exits
    /// with 1 when anything exceeds the tolerance.
    Check(cmd_check::CheckArgs),
    /// Work with stone stocks.
    #[command(subcommand)]
    Stones(StonesCommand),
}

#[derive(Debug, Subcommand)]
enum StonesCommand {
    /// Generate realistic irregular stones as binary PLY files.
    Generate(cmd_stones::GenerateArgs),
}

/// The exit code of a run stopped by SIGINT or SIGTERM (128 + SIGINT, as shells report Ctrl-C).
pub const INTERRUPTED_EXIT: i32 = 130;

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(err) if err.downcast_ref::<cmd_plan::Interrupted>().is_some() => {
            #[allow(clippy::print_stderr, reason = "the one report of an interrupted run")]
            {
                eprintln!("cairn plan: {err}");
            }
            ExitCode::from(INTERRUPTED_EXIT as u8)
        }
        Err(err) => {
            #[allow(clippy::print_stderr, reason = "the one error report of the CLI")]
            {
                eprintln!("error: {err:#}");
            }
            ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<ExitCode> {
    let args = Args::parse();
    if let Some(threads) = args.threads {
        let threads = config::validate::threads(threads)?;
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
            .map_err(|err| anyhow::anyhow!("starting {threads} worker threads: {err}"))?;
    }
    match &args.command {
        Command::Plan(plan) => cmd_plan::run(plan, args.quiet)?,
        Command::Settle(settle) => cmd_settle::run(settle)?,
        Command::Check(check) => {
            if !cmd_check::run(check)? {
                return Ok(ExitCode::FAILURE);
            }
        }
        Command::Stones(StonesCommand::Generate(generate)) => {
            cmd_stones::run_generate(generate, args.quiet)?;
        }
    }
    Ok(ExitCode::SUCCESS)
}
