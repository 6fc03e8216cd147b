//! `waymark agents [NAME]` and `waymark presets [show NAME]`: what can be trained, and with which
//! budget, printed as the data the harness uses.

use anyhow::Result;
use clap::Subcommand;

use waymark_agents::agent::default_config;
use waymark_agents::preset::{Preset, BUILTIN};

/// The agents this binary links. Each registers itself (typetag); this list only orders the
/// listing, and `waymark agents NAME` works for any registered agent.
const KNOWN_AGENTS: [&str; 1] = ["gcbc"];

/// Lists agents, or prints one agent's default config as JSON.
pub fn run_agents(name: Option<String>) -> Result<()> {
    match name {
        Some(name) => println!("{}", serde_json::to_string_pretty(&default_config(&name)?)?),
        None => {
            for name in KNOWN_AGENTS {
                println!("{name}");
            }
            println!("(`waymark agents NAME` prints its default config; pass an edited copy as `waymark train FILE.json`)");
        }
    }
    Ok(())
}

#[derive(Subcommand)]
pub enum PresetsCommand {
    /// List the built-in presets.
    List,
    /// Print a preset (built-in name or .toml file) as TOML.
    Show { name: String },
}

pub fn run_presets(command: Option<PresetsCommand>) -> Result<()> {
    match command.unwrap_or(PresetsCommand::List) {
        PresetsCommand::List => {
            for (name, _) in BUILTIN {
                let p = Preset::load(name).map_err(anyhow::Error::msg)?;
                println!("{name:<6} {:>8} steps, batch {:>4}: {}", p.train_steps, p.batch_size, p.description);
            }
        }
        PresetsCommand::Show { name } => match BUILTIN.iter().find(|(n, _)| *n == name) {
            Some((_, text)) => print!("{text}"),
            None => print!("{}", toml::to_string(&Preset::load(&name).map_err(anyhow::Error::msg)?)?),
        },
    }
    Ok(())
}
