//! `trackdrop schema`: the layout of every message, as the vehicle serves it.

use anyhow::Context;
use trackdrop_schema::{markdown, Schema};

#[derive(clap::Args)]
pub struct SchemaArgs {
    /// Rewrite the generated tables of this catalogue (docs/messages.md) instead of printing
    /// the schema's JSON.
    #[arg(long, value_name = "FILE")]
    docs: Option<std::path::PathBuf>,
}

pub fn run(args: &SchemaArgs) -> anyhow::Result<()> {
    let schema = Schema::traced()?;
    let Some(path) = &args.docs else {
        println!("{}", schema.to_json());
        return Ok(());
    };
    let document =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let rewritten = markdown::rewrite(&document, &schema).with_context(|| {
        format!(
            "{} has no generated part: put the lines\n{}\n{}\nwhere it goes",
            path.display(),
            markdown::BEGIN,
            markdown::END
        )
    })?;
    std::fs::write(path, rewritten).with_context(|| format!("cannot write {}", path.display()))
}
