//! `radsurf scenario ...`: validate a scenario file, or print the embedded default.

use anyhow::{Context, Result};
use clap::Subcommand;
use radsurf_sim::{Scenario, DEFAULT_SCENARIO};
use std::path::{Path, PathBuf};

/// Subcommands of `radsurf scenario`.
#[derive(Debug, Subcommand)]
pub enum ScenarioCommand {
    /// Validate a scenario file and print a short summary.
    Check {
        /// The TOML file.
        file: PathBuf,
        /// Print one JSON object.
        #[arg(long)]
        json: bool,
    },
    /// Print the embedded default scenario.
    Show,
}

/// Reads and validates a scenario file, or the embedded default when `path` is `None`.
pub fn load(path: Option<&Path>) -> Result<Scenario> {
    match path {
        None => Ok(Scenario::default_scenario()),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read scenario file {}", p.display()))?;
            Scenario::from_toml(&text).with_context(|| format!("invalid scenario {}", p.display()))
        }
    }
}

/// Runs a `radsurf scenario` subcommand.
pub fn run(cmd: ScenarioCommand) -> Result<()> {
    match cmd {
        ScenarioCommand::Show => {
            print!("{DEFAULT_SCENARIO}");
            Ok(())
        }
        ScenarioCommand::Check { file, json } => {
            let s = load(Some(&file))?;
            if json {
                let h = s.file.region.cell_size_m;
                let v = serde_json::json!({
                    "name": s.file.name,
                    "region_area_m2": s.region.area(),
                    "cells": (s.region.area() / (h * h)).round(),
                    "robots": s.robots.len(),
                    "sources": s.sources.len(),
                    "strategy": s.file.control.strategy.name(),
                });
                println!("{v}");
            } else {
                println!("ok: {}", s.summary());
            }
            Ok(())
        }
    }
}
