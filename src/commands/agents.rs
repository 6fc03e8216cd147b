//! `waymark agents [NAME]` and `waymark presets [show NAME]`: what can be trained, and with which
//! budget, printed as the data the harness uses.

use anyhow::Result;
use clap::Subcommand;

use waymark_learn::agent::{default_config, named_configs};
use waymark_learn::preset::{BUILTIN, MAZE_SETTINGS, Preset};

/// Lists agents, or prints one agent's default config as JSON.
pub fn run_agents(name: Option<String>) -> Result<()> {
    match name {
        Some(name) => println!("{}", serde_json::to_string_pretty(&default_config(&name)?)?),
        None => {
            // Every agent crate linked into this binary registers its named configurations.
            let configs = named_configs();
            let width = configs.iter().map(|c| c.name.len()).max().unwrap_or(0);
            for config in configs {
                println!("{:<width$} {}", config.name, config.summary);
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
    /// Print the per-maze agent settings `waymark train` applies to named agents.
    Mazes,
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
        PresetsCommand::Mazes => print!("{MAZE_SETTINGS}"),
    }
    Ok(())
}
