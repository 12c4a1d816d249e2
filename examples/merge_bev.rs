//! Merges the output folders of run_bev shards into one metrics.json and summary.json in
//! run_bev's formats, the confusion matrices summed (docs/scale_out.md).
//!
//!   cargo run --release --example merge_bev -- OUT0 OUT1 OUT2 --out DIR [--input SET] [--force]
//!
//! Exit status: 0 merged, every frame (with --input) and every shard present; 2 merged with
//! frames or shards missing (named on stderr and, frames, in DIR/summary.json's `failed`);
//! 1 nothing merged (a duplicated frame, unreadable or mismatched inputs, output refused).

use std::path::PathBuf;
use std::process::ExitCode;

use bevrt::bev::Rig;
use bevrt::pipeline::merge::{merge, MergeOptions};
use clap::Parser;

#[derive(Parser, Debug)]
#[command(about = "Merge run_bev output folders (shards) into one metrics.json and summary.json")]
struct Args {
    /// Output folders of run_bev runs (e.g. the shards 0/N .. N-1/N of one set).
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Folder for the merged metrics.json and summary.json.
    #[arg(long)]
    out: PathBuf,
    /// Write into an existing output folder that is not empty.
    #[arg(long)]
    force: bool,
    /// The input set of the runs: name every frame of it that no input holds.
    #[arg(long, value_name = "SET")]
    input: Option<PathBuf>,
    /// Rig folder (its cameras are the set's folders).
    #[arg(long, default_value_os_t = Rig::default_dir())]
    rig: PathBuf,
    /// Print the merged summary as one JSON line on stdout.
    #[arg(long)]
    json: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let opts = MergeOptions {
        inputs: args.inputs,
        out: args.out,
        force: args.force,
        set: args.input,
        rig: args.rig,
    };
    match merge(&opts) {
        Ok(m) => {
            for f in &m.missing {
                eprintln!("error: frame `{f}`: in none of the merged outputs (missing)");
            }
            for s in &m.missing_shards {
                eprintln!("error: shard {s}: among none of the merged outputs (missing)");
            }
            m.report.print_summary("merge_bev", args.json);
            if m.complete() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(2)
            }
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}
