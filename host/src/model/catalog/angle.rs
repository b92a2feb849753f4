//! Angles in catalog files: a number of radians or a string such as `"-pi/2"` or `"90deg"`.

use super::*;

/// Parses an angle: a number of radians (`"1.5708"`, `"0.3rad"`), a multiple of π (`"pi"`,
/// `"-pi/2"`, `"3*pi/4"`, `"3pi/4"`, `"2pi"`) or degrees (`"90deg"`, `"-12.5 deg"`). Spaces are
/// ignored. Total: anything else, and any non-finite result, is an `Err` with the reason.
pub fn parse_angle(text: &str) -> Result<f64, String> {
    let s: String = text.chars().filter(|c| !c.is_whitespace()).collect();
    let (sign, body) = match s.strip_prefix('-') {
        Some(rest) => (-1.0, rest),
        None => (1.0, s.strip_prefix('+').unwrap_or(&s)),
    };
    let number = |t: &str| -> Result<f64, String> {
        // Plain decimal numbers only: no "inf", "nan", no second sign.
        let ok = !t.is_empty()
            && t.chars().all(|c| c.is_ascii_digit() || matches!(c, '.' | 'e' | 'E' | '-' | '+'))
            && t.starts_with(|c: char| c.is_ascii_digit() || c == '.');
        if !ok {
            return Err(format!("`{t}` is not a number"));
        }
        t.parse::<f64>().map_err(|e| format!("`{t}`: {e}"))
    };
    let value = if let Some(deg) = body.strip_suffix("deg") {
        number(deg)?.to_radians()
    } else if let Some(rad) = body.strip_suffix("rad") {
        number(rad)?
    } else if let Some((factor, rest)) = body.split_once("pi") {
        let factor = factor.strip_suffix('*').unwrap_or(factor);
        let factor = if factor.is_empty() { 1.0 } else { number(factor)? };
        let divisor = match rest {
            "" => 1.0,
            r => match r.strip_prefix('/') {
                Some(d) => number(d)?,
                None => return Err(format!("unexpected `{r}` after `pi`")),
            },
        };
        factor * std::f64::consts::PI / divisor
    } else {
        number(body)?
    };
    let value = sign * value;
    if value.is_finite() {
        Ok(value)
    } else {
        Err("not a finite angle".into())
    }
}

/// An angle as written in TOML: a number (rad) or a string for [`parse_angle`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(super) struct Angle {
    pub(super) rad: f64,
    /// Written as a string (so it was meant as an angle).
    pub(super) text: bool,
}

impl<'de> Deserialize<'de> for Angle {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = Angle;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(r#"an angle: radians, or a string like "pi/2", "-pi", "3*pi/4", "90deg""#)
            }
            fn visit_f64<E>(self, v: f64) -> Result<Angle, E> {
                Ok(Angle { rad: v, text: false })
            }
            fn visit_i64<E>(self, v: i64) -> Result<Angle, E> {
                Ok(Angle { rad: v as f64, text: false })
            }
            fn visit_u64<E>(self, v: u64) -> Result<Angle, E> {
                Ok(Angle { rad: v as f64, text: false })
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Angle, E> {
                parse_angle(v)
                    .map(|rad| Angle { rad, text: true })
                    .map_err(|e| E::custom(format!("invalid angle {v:?}: {e}")))
            }
        }
        d.deserialize_any(V)
    }
}
