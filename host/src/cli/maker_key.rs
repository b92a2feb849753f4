//! Where a command takes the maker key from (`write-record`, `identify --write`,
//! `record encode --key-out`): the maker key is the secret every module's service-mode key is
//! derived from ([`protocol::auth`]). It is never a command-line *value* (a process list and a
//! shell history would show it): it comes from
//!
//! 1. `--maker-key FILE`, else
//! 2. the environment variable `MODROB_MAKER_KEY` (64 hexadecimal digits), else
//! 3. the file named by `MODROB_MAKER_KEY_FILE`, else
//! 4. for the built-in emulator (`sim:` buses) only: the emulator's public **test** maker key
//!    (`sim::emulator::TEST_MAKER_KEY`); a real bus (`socketcan:`, `unix:`) is an error.
//!
//! A key file holds 64 hexadecimal digits (surrounding whitespace ignored) or exactly 32 raw bytes.
use crate::coordinator::bus::BusSpec;
use crate::coordinator::records::MakerKey;
use std::path::PathBuf;

/// Environment variable with the maker key as 64 hexadecimal digits.
pub const ENV_KEY: &str = "MODROB_MAKER_KEY";
/// Environment variable with the path of a maker-key file.
pub const ENV_KEY_FILE: &str = "MODROB_MAKER_KEY_FILE";

/// The maker key option.
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct MakerKeyArgs {
    /// File with the maker key that module keys derive from (64 hex digits or 32 raw bytes; never
    /// the key itself on the command line). Default: $MODROB_MAKER_KEY (hex), then the file
    /// $MODROB_MAKER_KEY_FILE; on a sim: bus the emulator's built-in TEST maker key.
    #[arg(long, value_name = "FILE")]
    pub maker_key: Option<PathBuf>,
}

fn from_file(what: &str, path: &std::path::Path) -> Result<MakerKey, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("{what} {}: {e}", path.display()))?;
    MakerKey::parse(&bytes).map_err(|e| format!("{what} {}: {e}", path.display()))
}

impl MakerKeyArgs {
    /// The key from the option or the environment (`env` looks a variable up), `None` if neither
    /// gives one. Errors name the source, never the key.
    pub fn explicit_with(&self, env: impl Fn(&str) -> Option<String>) -> Result<Option<MakerKey>, String> {
        if let Some(p) = &self.maker_key {
            return from_file("--maker-key", p).map(Some);
        }
        if let Some(hex) = env(ENV_KEY) {
            return MakerKey::parse(hex.as_bytes()).map(Some).map_err(|e| format!("${ENV_KEY}: {e}"));
        }
        if let Some(p) = env(ENV_KEY_FILE) {
            return from_file(&format!("${ENV_KEY_FILE}"), std::path::Path::new(&p)).map(Some);
        }
        Ok(None)
    }

    /// The key for a record write on `bus` (module docs: option, environment, the test key for
    /// `sim:` only).
    pub fn for_bus_with(&self, bus: &BusSpec, env: impl Fn(&str) -> Option<String>) -> Result<MakerKey, String> {
        if let Some(k) = self.explicit_with(env)? {
            return Ok(k);
        }
        match bus {
            #[cfg(feature = "emulator")]
            BusSpec::Sim(_) => Ok(MakerKey(sim::emulator::TEST_MAKER_KEY)),
            _ => Err(format!(
                "no maker key for {bus}: a record write on a real bus needs the maker key the modules were provisioned from: --maker-key FILE, or ${ENV_KEY} (64 hex digits), or ${ENV_KEY_FILE} (the built-in test key serves only the built-in emulator, sim:)"
            )),
        }
    }

    /// [`MakerKeyArgs::for_bus_with`] with the process environment.
    pub fn for_bus(&self, bus: &BusSpec) -> Result<MakerKey, String> {
        self.for_bus_with(bus, |k| std::env::var(k).ok())
    }

    /// [`MakerKeyArgs::explicit_with`] with the process environment.
    pub fn explicit(&self) -> Result<Option<MakerKey>, String> {
        self.explicit_with(|k| std::env::var(k).ok())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_option_wins_then_the_variables_and_the_test_key_only_for_sim() {
        let dir = std::env::temp_dir().join(format!("modrob-maker-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("maker.key");
        std::fs::write(&file, [1u8; 32]).unwrap();
        let hex2 = "02".repeat(32);
        let none = |_: &str| None;
        let env_hex = |k: &str| (k == ENV_KEY).then(|| hex2.clone());
        let path = file.display().to_string();
        let env_file = |k: &str| (k == ENV_KEY_FILE).then(|| path.clone());
        let opt = MakerKeyArgs { maker_key: Some(file.clone()) };
        let real: BusSpec = "socketcan:can0".parse().unwrap();
        assert_eq!(opt.for_bus_with(&real, env_hex).unwrap(), MakerKey([1; 32]));
        let no = MakerKeyArgs::default();
        assert_eq!(no.for_bus_with(&real, env_hex).unwrap(), MakerKey([2; 32]));
        assert_eq!(no.for_bus_with(&real, env_file).unwrap(), MakerKey([1; 32]));
        let e = no.for_bus_with(&real, none).unwrap_err();
        assert!(e.contains("no maker key for socketcan:can0") && e.contains("--maker-key FILE"), "{e}");
        #[cfg(feature = "emulator")]
        assert_eq!(
            no.for_bus_with(&"sim:lwa4p".parse().unwrap(), none).unwrap(),
            MakerKey(sim::emulator::TEST_MAKER_KEY)
        );
        let bad = |k: &str| (k == ENV_KEY).then(|| "xyz".to_string());
        assert!(no.for_bus_with(&real, bad).unwrap_err().starts_with("$MODROB_MAKER_KEY: not a maker key"));
        let missing = MakerKeyArgs { maker_key: Some(dir.join("nope")) };
        assert!(missing.explicit_with(none).unwrap_err().starts_with("--maker-key "));
        std::fs::remove_dir_all(&dir).ok();
    }
}
