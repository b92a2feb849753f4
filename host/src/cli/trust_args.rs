//! The record-authenticity options of every command that discovers modules (`run`, `discover`,
//! `identify`, `check-model --bus`, `write-record`) and of `record show`
//! ([`crate::coordinator::trust`]).
use crate::coordinator::trust::{self, Trust, TrustedMaker};
use std::path::PathBuf;

/// The trusted-makers file option alone (`record show`, which only reports).
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct TrustedMakersArg {
    /// Trusted-makers file: TOML `[[maker]]` entries with `name` and `public_key` (64 hex digits),
    /// as `modrob record public-key` prints them. A module's record is accepted only if one of
    /// these makers signed it (on the built-in sim: emulator, also the built-in test maker).
    /// Default: the file named by $MODROB_TRUSTED_MAKERS.
    #[arg(long, value_name = "FILE")]
    pub trusted_makers: Option<PathBuf>,
}

impl TrustedMakersArg {
    /// The makers of the option's file, else of `$MODROB_TRUSTED_MAKERS`'s (`env` looks it up),
    /// else none. Errors name the file, the entry and the field.
    pub fn makers_with(&self, env: impl Fn(&str) -> Option<String>) -> Result<Vec<TrustedMaker>, String> {
        let path = self.trusted_makers.clone().or_else(|| env(trust::ENV_TRUSTED_MAKERS).map(PathBuf::from));
        path.map_or(Ok(Vec::new()), |p| trust::load_trusted_makers(&p))
    }

    /// [`TrustedMakersArg::makers_with`] with the process environment.
    pub fn makers(&self) -> Result<Vec<TrustedMaker>, String> {
        self.makers_with(|k| std::env::var(k).ok())
    }
}

/// The trusted-makers file and `--allow-unsigned`.
#[derive(Debug, Clone, Default, PartialEq, clap::Args)]
pub struct TrustArgs {
    #[command(flatten)]
    pub file: TrustedMakersArg,
    /// Accept module records that no trusted maker signed (unsigned, unknown maker, or a
    /// signature that does not verify), with a warning naming each such module. For the lab
    /// bench only: a forged record makes a wrong controller.
    #[arg(long)]
    pub allow_unsigned: bool,
}

impl TrustArgs {
    /// What discovery trusts ([`Trust`]): the file's makers, the test maker on the in-process
    /// emulator, `--allow-unsigned`.
    pub fn trust(&self) -> Result<Trust, String> {
        Ok(Trust { makers: self.file.makers()?, allow_unsigned: self.allow_unsigned, ..Trust::default() })
    }
}

/// One warning line per module whose record was accepted only by `--allow-unsigned` (empty if
/// every record is signed by a trusted maker).
pub fn unverified_warnings(d: &crate::coordinator::discovery::Discovery) -> Vec<String> {
    d.modules
        .iter()
        .filter_map(|m| match &m.authenticity {
            trust::Authenticity::Unverified { reason } => Some(format!(
                "warning: module {} (serial {}): record not signed by a trusted maker ({reason}); accepted by --allow-unsigned",
                m.index + 1,
                m.serial
            )),
            trust::Authenticity::Signed { .. } => None,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_file_comes_from_the_option_else_the_environment_and_errors_name_it() {
        let dir = std::env::temp_dir().join(format!("modrob-trust-args-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("makers.toml");
        std::fs::write(&f, trust::entry("ACME", &trust::test_maker_public_key())).unwrap();
        let none = TrustedMakersArg::default();
        assert_eq!(none.makers_with(|_| None).unwrap(), vec![]);
        let env = |k: &str| (k == trust::ENV_TRUSTED_MAKERS).then(|| f.display().to_string());
        assert_eq!(none.makers_with(env).unwrap()[0].name, "ACME");
        let missing = TrustedMakersArg { trusted_makers: Some(dir.join("nope.toml")) };
        let e = missing.makers_with(env).unwrap_err();
        assert!(e.starts_with("trusted-makers file ") && e.contains("nope.toml"), "{e}");
        std::fs::write(&f, "[[maker]]\nname = \"x\"\npublic_key = \"zz\"\n").unwrap();
        let e = TrustedMakersArg { trusted_makers: Some(f.clone()) }.makers_with(|_| None).unwrap_err();
        assert!(e.contains("makers.toml: maker 1 (\"x\"): public_key"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
