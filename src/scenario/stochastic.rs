//! W and the distribution of w from a `[uncertainty.stochastic]`-like table (also
//! `[plant.noise]`), one function per part of the table, in the order the checks run.

use nalgebra::DVector;

use super::raw::{RawComponent, RawStochastic};
use super::{boxset, invalid, keyed, matrix, polytope, vector, weight, ScenarioError};
use crate::display::Num;
use crate::sets::BoxSet;
use crate::uncertainty::{
    ComponentShape, DisturbanceSet, MixtureComponent, StochasticDisturbance, StochasticKind,
    TighteningSource,
};

/// W and the distribution of w from a `[uncertainty.stochastic]`-like table (also
/// `[plant.noise]`), through [`StochasticDisturbance::new`]'s checks; `wkey` names the table.
pub(super) fn stochastic(
    wkey: &str,
    rs: &RawStochastic,
    n: usize,
) -> Result<StochasticDisturbance, ScenarioError> {
    let w_set = w_set(wkey, rs, n)?;
    let kind = kind(wkey, rs, &w_set, n)?;
    check_unused(wkey, rs, &w_set)?;
    let source = tightening_source(wkey, rs)?;
    let outside = outside_probability(wkey, rs)?;
    StochasticDisturbance::new(w_set, kind, wkey)
        .and_then(|w| w.with_tightening(source, wkey))
        .map(|w| w.with_outside_probability(outside))
        .map_err(|e| keyed(wkey, e.to_string()))
}

/// W: a box (lower and upper) or a polytope (H and h).
fn w_set(wkey: &str, rs: &RawStochastic, n: usize) -> Result<DisturbanceSet, ScenarioError> {
    Ok(match (&rs.lower, &rs.upper, &rs.H, &rs.h) {
        (Some(lo), Some(hi), None, None) => DisturbanceSet::Box(boxset(wkey, lo, hi, n)?),
        (None, None, Some(h), Some(rhs)) => polytope(wkey, h, rhs, n)?,
        _ => {
            return Err(invalid(
                wkey,
                "give W either as a box (lower and upper) or as a polytope (H and h)",
            ))
        }
    })
}

/// The distribution of w on `w_set`.
fn kind(
    wkey: &str,
    rs: &RawStochastic,
    w_set: &DisturbanceSet,
    n: usize,
) -> Result<StochasticKind, ScenarioError> {
    Ok(match rs.distribution.as_str() {
        "truncated_gaussian" => {
            let cov = rs
                .covariance
                .as_ref()
                .ok_or_else(|| invalid(&format!("{wkey}.covariance"), "required for truncated_gaussian"))?;
            StochasticKind::TruncatedGaussian {
                covariance: weight(&format!("{wkey}.covariance"), cov, n, true)?,
            }
        }
        "uniform" => {
            if rs.covariance.is_some() {
                return Err(invalid(
                    &format!("{wkey}.covariance"),
                    "not used by the uniform distribution; remove it",
                ));
            }
            StochasticKind::Uniform
        }
        "empirical" => empirical(wkey, rs)?,
        "beta" => beta(wkey, rs, w_set, n)?,
        "mixture" => mixture(wkey, rs, w_set, n)?,
        other => {
            return Err(invalid(
                &format!("{wkey}.distribution"),
                format!("unknown distribution \"{other}\"; expected \"truncated_gaussian\", \"uniform\", \"beta\", \"mixture\" or \"empirical\""),
            ))
        }
    })
}

/// `empirical`: the samples, one per row, no covariance.
fn empirical(wkey: &str, rs: &RawStochastic) -> Result<StochasticKind, ScenarioError> {
    if rs.covariance.is_some() {
        return Err(invalid(
            &format!("{wkey}.covariance"),
            "not used by the empirical distribution; remove it",
        ));
    }
    let skey = format!("{wkey}.samples");
    let rows = rs
        .samples
        .as_ref()
        .ok_or_else(|| invalid(&skey, "required for empirical (one sample per row)"))?;
    if rows.len() > crate::uncertainty::MAX_EMPIRICAL_SAMPLES {
        return Err(invalid(
            &skey,
            format!(
                "at most {} samples, found {}",
                crate::uncertainty::MAX_EMPIRICAL_SAMPLES,
                rows.len()
            ),
        ));
    }
    Ok(StochasticKind::Empirical {
        samples: matrix(&skey, rows, None)?.transpose(),
    })
}

/// `beta`: a and b per state, on a box W.
fn beta(
    wkey: &str,
    rs: &RawStochastic,
    w_set: &DisturbanceSet,
    n: usize,
) -> Result<StochasticKind, ScenarioError> {
    let DisturbanceSet::Box(_) = w_set else {
        return Err(invalid(
            wkey,
            "the beta distribution needs W as a box (lower and upper)",
        ));
    };
    match (&rs.a, &rs.b) {
        (Some(a), Some(b)) => Ok(StochasticKind::Beta {
            a: vector(&format!("{wkey}.a"), a, Some(n))?,
            b: vector(&format!("{wkey}.b"), b, Some(n))?,
        }),
        _ => Err(invalid(
            wkey,
            "the beta distribution needs both a and b (one per state; a = b = 0.5 is the arcsine law)",
        )),
    }
}

/// `mixture`: its components, each on its own box or W's bounding box.
fn mixture(
    wkey: &str,
    rs: &RawStochastic,
    w_set: &DisturbanceSet,
    n: usize,
) -> Result<StochasticKind, ScenarioError> {
    let ckey = format!("{wkey}.components");
    let list = rs
        .components
        .as_ref()
        .ok_or_else(|| invalid(&ckey, "required for mixture (an array of tables)"))?;
    if list.is_empty() || list.len() > crate::uncertainty::MAX_MIXTURE_COMPONENTS {
        return Err(invalid(
            &ckey,
            format!(
                "needs between 1 and {} components, found {}",
                crate::uncertainty::MAX_MIXTURE_COMPONENTS,
                list.len()
            ),
        ));
    }
    let bbox = w_set
        .bounding_box()
        .map_err(|e| invalid(wkey, e.to_string()))?;
    let components = list
        .iter()
        .enumerate()
        .map(|(c, rc)| component(&format!("{ckey}[{c}]"), rc, &bbox, n))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(StochasticKind::Mixture { components })
}

/// Keys of another distribution refused (samples, a, b, components), W centred between the
/// samples' check and the others' as before.
fn check_unused(
    wkey: &str,
    rs: &RawStochastic,
    w_set: &DisturbanceSet,
) -> Result<(), ScenarioError> {
    if rs.samples.is_some() && rs.distribution != "empirical" {
        return Err(invalid(
            &format!("{wkey}.samples"),
            "used only by the empirical distribution; remove it",
        ));
    }
    crate::checks::w_centred(wkey, w_set)?;
    for (given, what, dist) in [
        (rs.a.is_some(), "a", "beta"),
        (rs.b.is_some(), "b", "beta"),
        (rs.components.is_some(), "components", "mixture"),
    ] {
        if given && rs.distribution != dist {
            return Err(invalid(
                &format!("{wkey}.{what}"),
                format!("used only by the {dist} distribution; remove it"),
            ));
        }
    }
    Ok(())
}

/// Where the tightening's quantiles come from; the plant's noise has none.
fn tightening_source(wkey: &str, rs: &RawStochastic) -> Result<TighteningSource, ScenarioError> {
    Ok(match rs.tightening.as_deref() {
        None | Some("distribution") => TighteningSource::Distribution,
        Some("blocks") if wkey == "plant.noise" => {
            return Err(invalid(
                &format!("{wkey}.tightening"),
                "the plant's noise is what the plant draws, not what the controller is designed for; remove it (it belongs in [uncertainty.stochastic])",
            ))
        }
        Some("blocks") => TighteningSource::Blocks,
        Some(other) => {
            return Err(invalid(
                &format!("{wkey}.tightening"),
                format!("unknown \"{other}\"; expected \"distribution\" or \"blocks\""),
            ))
        }
    })
}

/// The bound on the probability of w outside W; the plant's noise has none.
fn outside_probability(wkey: &str, rs: &RawStochastic) -> Result<Option<f64>, ScenarioError> {
    Ok(match rs.outside_probability {
        None => None,
        Some(_) if wkey == "plant.noise" => {
            return Err(invalid(
                &format!("{wkey}.outside_probability"),
                "the plant's noise is what the plant draws, inside its W by construction; remove it (a bound from data belongs in [uncertainty.stochastic])",
            ))
        }
        Some(v) if (0.0..1.0).contains(&v) => Some(v),
        Some(v) => {
            return Err(invalid(
                &format!("{wkey}.outside_probability"),
                format!("a probability bound in [0, 1), got {}", Num(v)),
            ))
        }
    })
}

/// One component of a mixture, on its own box (default: W's bounding box).
fn component(
    key: &str,
    rc: &RawComponent,
    bbox: &BoxSet,
    n: usize,
) -> Result<MixtureComponent, ScenarioError> {
    let support = match (&rc.lower, &rc.upper) {
        (None, None) => bbox.clone(),
        (Some(lo), Some(hi)) => boxset(key, lo, hi, n)?,
        _ => {
            return Err(invalid(
                key,
                "give both lower and upper (its box), or neither (W's box)",
            ))
        }
    };
    let unused = |given: bool, what: &str| -> Result<(), ScenarioError> {
        if given {
            return Err(invalid(
                &format!("{key}.{what}"),
                format!("not used by a {} component; remove it", rc.distribution),
            ));
        }
        Ok(())
    };
    let shape = match rc.distribution.as_str() {
        "uniform" => {
            unused(rc.a.is_some() || rc.b.is_some(), "a/b")?;
            unused(rc.mean.is_some() || rc.variance.is_some(), "mean/variance")?;
            ComponentShape::Uniform
        }
        "beta" => {
            unused(rc.mean.is_some() || rc.variance.is_some(), "mean/variance")?;
            match (&rc.a, &rc.b) {
                (Some(a), Some(b)) => ComponentShape::Beta {
                    a: vector(&format!("{key}.a"), a, Some(n))?,
                    b: vector(&format!("{key}.b"), b, Some(n))?,
                },
                _ => return Err(invalid(key, "a beta component needs both a and b (one per state)")),
            }
        }
        "truncated_gaussian" => {
            unused(rc.a.is_some() || rc.b.is_some(), "a/b")?;
            let variance = rc
                .variance
                .as_ref()
                .ok_or_else(|| invalid(&format!("{key}.variance"), "required for a truncated_gaussian component (one per state: the components have independent coordinates)"))?;
            ComponentShape::TruncatedGaussian {
                mean: match &rc.mean {
                    Some(m) => vector(&format!("{key}.mean"), m, Some(n))?,
                    None => DVector::zeros(n),
                },
                variance: vector(&format!("{key}.variance"), variance, Some(n))?,
            }
        }
        other => {
            return Err(invalid(
                &format!("{key}.distribution"),
                format!("unknown component distribution \"{other}\"; expected \"uniform\", \"beta\" or \"truncated_gaussian\""),
            ))
        }
    };
    Ok(MixtureComponent {
        weight: rc.weight,
        support,
        shape,
    })
}
