//! Identities and enrolment: `radsurf keys ...` by hand for real robots, and the local
//! enrolment that `swarm up` and `swarm run` do for a swarm on this machine.
//!
//! Files: a secret key file holds 64 hex digits (an Ed25519 seed) and is created with mode
//! 0600, never overwritten; a roster file is TOML (`swarm`, `operator`, `signature`,
//! `[[robots]] id, key`) signed by the operator. A swarm's state directory holds
//! `operator.key`, `roster.toml` and, for a local swarm, every `robot-<id>.key`.

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use radsurf_proto::trust::{Identity, PublicKey, Roster, SignedRoster};
use std::io::Write;
use std::path::{Path, PathBuf};

/// The operator's secret key in a swarm's state directory.
pub const OPERATOR_KEY: &str = "operator.key";
/// The roster in a swarm's state directory.
pub const ROSTER: &str = "roster.toml";

/// A local robot's secret key file name.
pub fn robot_key(id: u32) -> String {
    format!("robot-{id}.key")
}

/// `radsurf keys ...`.
#[derive(Debug, Subcommand)]
pub enum KeysCommand {
    /// Make a new key pair: writes the secret key file (mode 0600; never overwrites) and
    /// prints the public key.
    New {
        /// The secret key file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Print the public key of a secret key file.
    Public {
        /// The secret key file.
        key: PathBuf,
    },
    /// Sign a roster as the operator: the swarm's name and every robot's id and public key.
    Roster {
        /// The operator's secret key file.
        #[arg(long)]
        operator_key: PathBuf,
        /// The swarm's name.
        #[arg(long)]
        swarm: String,
        /// A robot: `ID=PUBLIC_KEY_HEX` (repeat per robot).
        #[arg(long = "robot", required = true)]
        robots: Vec<String>,
        /// The roster file to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Verify a roster file and print who is in it.
    Show {
        /// The roster file.
        roster: PathBuf,
    },
}

/// Runs `radsurf keys ...`.
pub fn run(cmd: KeysCommand) -> Result<()> {
    match cmd {
        KeysCommand::New { out } => {
            let id = Identity::from_seed(rand::random());
            write_secret(&out, &id.to_hex())?;
            println!("{}", id.public().to_hex());
            eprintln!("secret key written to {} (mode 0600)", out.display());
        }
        KeysCommand::Public { key } => println!("{}", load_identity(&key)?.public().to_hex()),
        KeysCommand::Roster {
            operator_key,
            swarm,
            robots,
            out,
        } => {
            let operator = load_identity(&operator_key)?;
            let mut list = Vec::new();
            for r in &robots {
                let (id, key) = r
                    .split_once('=')
                    .with_context(|| format!("--robot `{r}` is not ID=PUBLIC_KEY_HEX"))?;
                let id: u32 = id
                    .trim()
                    .parse()
                    .with_context(|| format!("--robot `{r}`: the id is not a number"))?;
                let key =
                    PublicKey::from_hex(key).with_context(|| format!("--robot `{r}`: the key"))?;
                list.push((id, key));
            }
            let roster = Roster {
                swarm,
                operator: operator.public(),
                robots: list,
            }
            .sign(&operator)?;
            std::fs::write(&out, roster.to_toml())
                .with_context(|| format!("cannot write {}", out.display()))?;
            println!(
                "roster of swarm `{}` with {} robot(s) signed and written to {}",
                roster.roster.swarm,
                roster.roster.robots.len(),
                out.display()
            );
        }
        KeysCommand::Show { roster } => {
            let r = load_roster(&roster)?;
            println!(
                "swarm `{}`; operator {}; signature verifies",
                r.roster.swarm,
                r.roster.operator.to_hex()
            );
            for (id, k) in &r.roster.robots {
                println!("robot {id}: {}", k.to_hex());
            }
        }
    }
    Ok(())
}

/// Writes a secret key file with mode 0600; refuses to overwrite one.
pub fn write_secret(path: &Path, hex: &str) -> Result<()> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .with_context(|| {
            format!(
                "cannot create {} (an existing key is never overwritten)",
                path.display()
            )
        })?;
    writeln!(f, "{hex}")?;
    Ok(())
}

/// Reads a secret key file.
pub fn load_identity(path: &Path) -> Result<Identity> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read key {}", path.display()))?;
    Identity::from_hex(&text).with_context(|| format!("key {}", path.display()))
}

/// Reads and verifies a roster file.
pub fn load_roster(path: &Path) -> Result<SignedRoster> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read roster {}", path.display()))?;
    SignedRoster::from_toml(&text).with_context(|| format!("roster {}", path.display()))
}

/// The operator's key and the roster of a swarm's state directory, checked to belong
/// together.
pub fn load_operator(dir: &Path) -> Result<(Identity, SignedRoster)> {
    let operator = load_identity(&dir.join(OPERATOR_KEY))?;
    let roster = load_roster(&dir.join(ROSTER))?;
    if roster.roster.operator != operator.public() {
        bail!(
            "{} is not the key that signed {}",
            dir.join(OPERATOR_KEY).display(),
            dir.join(ROSTER).display()
        );
    }
    Ok((operator, roster))
}

/// Enrols a local swarm in `dir`: the operator's key and every robot's (each made once and
/// kept), and a roster of robots `ids` signed by the operator. Returns the roster.
pub fn enrol_local(dir: &Path, swarm: &str, ids: &[u32]) -> Result<SignedRoster> {
    let identity = |p: PathBuf| -> Result<Identity> {
        if p.exists() {
            load_identity(&p)
        } else {
            let id = Identity::from_seed(rand::random());
            write_secret(&p, &id.to_hex())?;
            Ok(id)
        }
    };
    let operator = identity(dir.join(OPERATOR_KEY))?;
    let mut robots = Vec::new();
    for &id in ids {
        robots.push((id, identity(dir.join(robot_key(id)))?.public()));
    }
    let roster = Roster {
        swarm: swarm.to_string(),
        operator: operator.public(),
        robots,
    }
    .sign(&operator)?;
    std::fs::write(dir.join(ROSTER), roster.to_toml())?;
    Ok(roster)
}
