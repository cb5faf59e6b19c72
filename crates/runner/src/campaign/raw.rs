//! The raw (serde) layer of a campaign file: typed tables with `deny_unknown_fields`, so toml
//! reports unknown keys and wrong types with their spans; parameter values stay
//! `Spanned<toml::Value>` for [`super::params`] to check.

use std::collections::BTreeMap;

use serde::Deserialize;
use serde::de::{self, Deserializer, MapAccess, Visitor};
use toml::{Spanned, Value};

use super::params::{kind_of, unknown_param};

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawFile {
    pub campaign: RawCampaign,
    #[serde(default)]
    pub sample: BTreeMap<String, Spanned<Value>>,
    #[serde(default)]
    pub material: BTreeMap<String, Spanned<Value>>,
    #[serde(default)]
    pub extract: BTreeMap<String, Spanned<Value>>,
    #[serde(default)]
    pub numerics: BTreeMap<String, Spanned<Value>>,
    #[serde(default)]
    pub steady: BTreeMap<String, Spanned<Value>>,
    #[serde(default)]
    pub load_paths: BTreeMap<String, RawLoadPath>,
    #[serde(default)]
    pub matrix: Vec<Spanned<RawMatrix>>,
    #[serde(default)]
    pub job: Vec<Spanned<BTreeMap<String, Spanned<Value>>>>,
    /// Resources of Slurm tasks and the run directory (`crate::slurm::config`).
    pub slurm: Option<crate::slurm::config::SlurmTable>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawCampaign {
    pub name: Spanned<String>,
    pub description: Option<String>,
    pub seed: Option<Spanned<Value>>,
    pub fidelity: Option<Spanned<Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawLoadPath {
    #[allow(dead_code)]
    pub description: Option<String>,
    pub stages: Vec<Spanned<RawStage>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawStage {
    pub name: Option<String>,
    pub strain_rate: Option<Spanned<RawRate>>,
    pub servo: Option<RawServo>,
    pub end: Option<Spanned<RawEnd>>,
    pub extract_every: Option<Spanned<u64>>,
    pub relax: Option<Spanned<bool>>,
    pub mu: Option<Spanned<f64>>,
    pub stop_if_dynamic: Option<Spanned<bool>>,
    /// Splice the stages of another load path here (`times` times, default 1).
    #[serde(rename = "use")]
    pub use_path: Option<Spanned<String>>,
    pub times: Option<Spanned<u32>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRate {
    pub e11: Option<Spanned<f64>>,
    pub e22: Option<Spanned<f64>>,
    pub e12: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawServo {
    pub s11: Option<Spanned<Target>>,
    pub s22: Option<Spanned<Target>>,
    pub s12: Option<Spanned<Target>>,
    pub mean: Option<Spanned<Target>>,
    pub gain: Option<Spanned<f64>>,
    pub ramp_cycles: Option<u64>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub(super) struct RawEnd {
    pub eps_t: Option<Spanned<f64>>,
    pub d_eps_t: Option<Spanned<f64>>,
    pub cycles: Option<Spanned<u64>>,
    pub steady_state: Option<bool>,
    pub servo_reached: Option<bool>,
    pub max_cycles: Option<Spanned<u64>>,
}

/// A servo target: a stress in Pa, or an expression of the job's σn: `"sigma_n"`,
/// `"k0*sigma_n"` (σn·K0, for anisotropic states) or `"F*sigma_n"` with a number F.
pub(super) enum Target {
    Num(f64),
    Expr(String),
}

impl<'de> Deserialize<'de> for Target {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Target;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a stress in Pa or \"sigma_n\", \"k0*sigma_n\", \"F*sigma_n\"")
            }
            fn visit_f64<E>(self, v: f64) -> Result<Target, E> {
                Ok(Target::Num(v))
            }
            fn visit_i64<E>(self, v: i64) -> Result<Target, E> {
                Ok(Target::Num(v as f64))
            }
            fn visit_u64<E>(self, v: u64) -> Result<Target, E> {
                Ok(Target::Num(v as f64))
            }
            fn visit_str<E>(self, v: &str) -> Result<Target, E> {
                Ok(Target::Expr(v.to_string()))
            }
        }
        d.deserialize_any(V)
    }
}

/// `[[matrix]]`: every key but `zip` is a list (a scalar counts as a one-element list) and an
/// axis of the cartesian product; each `zip` group is one axis whose lists vary together.
/// Axes nest in alphabetical order of their names (first outermost; toml tables are sorted),
/// zip groups innermost, in the order written; values in the order written.
pub(super) struct RawMatrix {
    pub axes: Vec<(String, Spanned<Value>)>,
    pub zips: Vec<Spanned<BTreeMap<String, Spanned<Value>>>>,
}

impl<'de> Deserialize<'de> for RawMatrix {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = RawMatrix;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a table of parameter lists")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut m: A) -> Result<RawMatrix, A::Error> {
                let mut axes = Vec::new();
                let mut zips = Vec::new();
                while let Some(k) = m.next_key::<String>()? {
                    if k == "zip" {
                        zips = m.next_value()?;
                    } else {
                        if kind_of(&k).is_none() {
                            return Err(de::Error::custom(unknown_param(&k)));
                        }
                        axes.push((k, m.next_value()?));
                    }
                }
                Ok(RawMatrix { axes, zips })
            }
        }
        d.deserialize_map(V)
    }
}
