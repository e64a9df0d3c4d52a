//! The model file (SPEC section 4): versioned JSON holding the thermal parameters, both FOR-curve
//! tables with their levels and fit residuals, and the provenance of the identification.
//!
//! Loading validates everything and every error names what and where, e.g.
//! `fod.curves[3].weights: invalid length 6, expected 7` or
//! `foa.curves[0].level_c must be finite`. Unknown keys are errors.

use crate::error::Error;
use crate::mlp::Weights;
use crate::preisach::{CurveTable, Npm};
use crate::thermal::ThermalParams;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The `format` tag every smactl model file carries.
pub const MODEL_FORMAT: &str = "smactl-model";
/// The model-file version this build reads and writes.
pub const MODEL_VERSION: u32 = 1;

/// One identified FOR curve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CurveFile {
    /// Temperature (C) the curve starts from.
    pub level_c: f64,
    /// Drive current (A) at which the reversal was made, when identified from a current sweep.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub level_current_a: Option<f64>,
    /// The rule a curve the data did not hold was derived by (e.g. `scaled_major`, from the
    /// two major branches; docs/identification.md); absent for a curve fitted on data.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rule: Option<String>,
    /// `[iw1, iw2, ib1, ib2, lw1, lw2, b]`.
    pub weights: [f64; 7],
    /// RMS residual of the fit, strain.
    pub rms: f64,
    /// Number of samples the curve was fitted on.
    pub samples: u64,
}

/// One table of curves (FOA or FOD), sorted by level.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TableFile {
    /// The curves, by increasing level.
    pub curves: Vec<CurveFile>,
}

/// The whole model file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    /// Always [`MODEL_FORMAT`].
    pub format: String,
    /// [`MODEL_VERSION`].
    pub version: u32,
    /// The wire's thermal parameters, the ones identification computed temperature with.
    pub thermal: ThermalParams,
    /// First-order ascending curves (heating).
    pub foa: TableFile,
    /// First-order descending curves (cooling).
    pub fod: TableFile,
    /// NPM reversal threshold, C.
    #[serde(default)]
    pub reversal_eps_c: f64,
    /// Where the model came from: tool version, backend, date, the log it was fitted from,
    /// identification settings. Free-form but JSON.
    #[serde(default)]
    pub provenance: BTreeMap<String, serde_json::Value>,
}

impl ModelFile {
    /// A model file from a model and its thermal parameters (residuals and provenance empty).
    pub fn from_npm(thermal: ThermalParams, npm: &Npm) -> Self {
        let table = |t: &CurveTable| TableFile {
            curves: t
                .levels
                .iter()
                .zip(&t.weights)
                .map(|(l, w)| CurveFile {
                    level_c: *l,
                    level_current_a: None,
                    rule: None,
                    weights: (*w).into(),
                    rms: 0.0,
                    samples: 0,
                })
                .collect(),
        };
        Self {
            format: MODEL_FORMAT.into(),
            version: MODEL_VERSION,
            thermal,
            foa: table(&npm.foa),
            fod: table(&npm.fod),
            reversal_eps_c: npm.reversal_eps_c,
            provenance: BTreeMap::new(),
        }
    }

    /// Parses and validates a model file; errors carry the JSON path of the problem.
    pub fn from_json(text: &str) -> Result<Self, Error> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let m: ModelFile = serde_path_to_error::deserialize(de).map_err(|e| {
            let path = e.path().to_string();
            Error::Model(format!("{path}: {}", e.into_inner()))
        })?;
        m.validate()?;
        Ok(m)
    }

    /// Serialises as pretty JSON (numbers round-trip exactly).
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).unwrap_or_default()
    }

    /// Checks format, version, finiteness, order and shapes.
    pub fn validate(&self) -> Result<(), Error> {
        if self.format != MODEL_FORMAT {
            return Err(Error::Model(format!(
                "format: expected \"{MODEL_FORMAT}\", got \"{}\"",
                self.format
            )));
        }
        if self.version != MODEL_VERSION {
            return Err(Error::Model(format!(
                "version: this smactl reads model version {MODEL_VERSION}, the file is version {}",
                self.version
            )));
        }
        self.thermal.validate().map_err(Error::Model)?;
        self.to_npm().map(|_| ())
    }

    /// The neural Preisach model the file describes.
    pub fn to_npm(&self) -> Result<Npm, Error> {
        let table = |name: &str, t: &TableFile| -> Result<CurveTable, Error> {
            for (i, c) in t.curves.iter().enumerate() {
                let where_ = format!("{name}.curves[{i}]");
                if !c.level_c.is_finite() {
                    return Err(Error::Model(format!("{where_}.level_c must be finite")));
                }
                if !(c.rms.is_finite() && c.rms >= 0.0) {
                    return Err(Error::Model(format!(
                        "{where_}.rms must be finite and >= 0"
                    )));
                }
            }
            let levels = t.curves.iter().map(|c| c.level_c).collect();
            let weights = t.curves.iter().map(|c| Weights::from(c.weights)).collect();
            CurveTable::new(name, levels, weights)
                .map_err(|e| Error::Model(e.to_string().replacen("model: ", "", 1)))
        };
        Npm::new(
            table("foa", &self.foa)?,
            table("fod", &self.fod)?,
            self.reversal_eps_c,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preisach::tests::synthetic;

    fn sample() -> ModelFile {
        ModelFile::from_npm(ThermalParams::thesis(), &synthetic())
    }

    #[test]
    fn roundtrips_exactly() {
        let m = sample();
        let back = ModelFile::from_json(&m.to_json()).unwrap();
        assert_eq!(back, m);
        assert_eq!(back.to_npm().unwrap(), synthetic());
    }

    fn error_of(edit: impl Fn(&mut serde_json::Value)) -> String {
        let mut v: serde_json::Value = serde_json::from_str(&sample().to_json()).unwrap();
        edit(&mut v);
        ModelFile::from_json(&v.to_string())
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn errors_name_what_and_where() {
        let e = error_of(|v| v["version"] = 7.into());
        assert!(e.contains("version") && e.contains('7'), "{e}");
        let e = error_of(|v| v["format"] = "other".into());
        assert!(e.contains("format"), "{e}");
        let e = error_of(|v| {
            v["fod"]["curves"][3]["weights"] = serde_json::json!([1, 2, 3, 4, 5, 6]);
        });
        assert!(e.contains("fod.curves[3].weights"), "{e}");
        let e = error_of(|v| v["foa"]["curves"][2]["level_c"] = 1e3.into());
        assert!(e.contains("foa.levels must increase"), "{e}");
        let e = error_of(|v| v["thermal"]["mass_g"] = (-1.0).into());
        assert!(e.contains("thermal.mass_g"), "{e}");
        let e = error_of(|v| v["thermal"]["bogus"] = 1.into());
        assert!(e.contains("thermal") && e.contains("bogus"), "{e}");
        let e = ModelFile::from_json("{\"format\": \"smactl-model\", \"version\": 1e999}")
            .unwrap_err()
            .to_string();
        assert!(e.contains("version"), "{e}");
        assert!(ModelFile::from_json("not json").is_err());
    }
}
