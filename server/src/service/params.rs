//! `cairn.v1.Parameters` and the planner's [`Params`], made from the one
//! schema ([`cairn_core::param_schema!`]): the validation of every set
//! field against its bounds, the merge of an override over a base, and the
//! resolved set as a message. Each destructures its message, so a proto
//! field the schema lacks (or the reverse) breaks the build here.

use crate::error::ServiceError;
use cairn_core::params::{Bounds, ParamValue, Params};
use cairn_proto::v1 as pb;

macro_rules! wire_params {
    ($(
        $(#[doc = $gdoc:literal])*
        $group:ident : $domain:ident, $wire:ident {
            $(
                $(#[doc = $doc:literal])*
                $name:ident : $ty:ty = $default:expr, $kind:ident($($b:expr),*), $unit:literal;
            )*
        }
    )*) => {
        /// Checks every set field of a parameter message against its
        /// bounds; the error names the field under `field`
        /// (`overrides.search.sim_iters`).
        pub fn validate(field: &str, p: &pb::Parameters) -> Result<(), ServiceError> {
            let pb::Parameters { $($group),* } = p;
            $(
                if let Some(g) = $group {
                    let pb::$wire { $($name),* } = g;
                    $(
                        if let Some(v) = $name {
                            Bounds::$kind($($b),*)
                                .check(<$ty as ParamValue>::number(*v))
                                .map_err(|problem| ServiceError::invalid(format!("{field}.{}.{}", stringify!($group), stringify!($name)), problem))?;
                        }
                    )*
                }
            )*
            Ok(())
        }

        /// `base` with every field `over` sets laid on top.
        pub fn apply_overrides(base: &Params, over: &pb::Parameters) -> Params {
            let pb::Parameters { $($group),* } = over;
            let mut p = base.clone();
            $(
                if let Some(g) = $group {
                    let pb::$wire { $($name),* } = g;
                    $( p.$group.$name = ParamValue::merged(p.$group.$name, *$name); )*
                }
            )*
            p
        }

        /// The resolved parameters as a message with every field set (but
        /// those unset by default, such as `mars.mean_stone_volume`).
        pub fn to_pb(p: &Params) -> pb::Parameters {
            let Params { $($group),* } = p;
            pb::Parameters {
                $(
                    $group: Some(pb::$wire { $($name: ParamValue::wire($group.$name)),* }),
                )*
            }
        }
    };
}

cairn_core::param_schema!(wire_params);

/// A site's stored parameters, resolved over Cairn's defaults.
pub fn site_params(site: &pb::Site) -> Params {
    apply_overrides(&Params::default(), site.parameters.as_ref().unwrap_or(&pb::Parameters::default()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use cairn_core::params::{FilterParams, SearchParams};

    #[test]
    fn resolved_parameters_round_trip() {
        let d = Params::default();
        assert_eq!(apply_overrides(&Params::default(), &to_pb(&d)), d);
        let mut changed = d.clone();
        changed.search.sim_iters = 42;
        changed.mars.mean_stone_volume = Some(1e-5);
        assert_eq!(apply_overrides(&Params::default(), &to_pb(&changed)), changed);
    }

    #[test]
    fn unset_override_fields_keep_the_base() {
        let over = pb::Parameters {
            search: Some(pb::SearchParameters { pose_inits: Some(5), ..Default::default() }),
            ..Default::default()
        };
        let p = apply_overrides(&Params::default(), &over);
        assert_eq!(p.search.pose_inits, 5);
        assert_eq!(p.search.sim_iters, SearchParams::default().sim_iters);
        assert_eq!(p.filter, FilterParams::default());
    }

    /// Every field of the schema is checked: a message setting only that
    /// field just past its bounds is refused, naming the field; the same
    /// message with the default passes.
    macro_rules! one_field_messages {
        ($(
            $(#[doc = $gdoc:literal])*
            $group:ident : $domain:ident, $wire:ident {
                $(
                    $(#[doc = $doc:literal])*
                    $name:ident : $ty:ty = $default:expr, $kind:ident($($b:expr),*), $unit:literal;
                )*
            }
        )*) => {
            vec![$($({
                let bounds = Bounds::$kind($($b),*);
                let bad = match bounds {
                    Bounds::Positive(hi) | Bounds::Range(_, hi) => hi * 2.0 + 1.0,
                    Bounds::Count(_, hi) => hi as f64 + 1.0,
                };
                let message = |v: f64| {
                    let mut g = pb::$wire::default();
                    g.$name = <$ty as ParamValue>::wire_from_number(v);
                    pb::Parameters { $group: Some(g), ..Default::default() }
                };
                let default = <$ty as ParamValue>::wire($default).map(<$ty as ParamValue>::number);
                (concat!(stringify!($group), ".", stringify!($name)), message(bad), default.map(message))
            }),*),*]
        };
    }

    #[test]
    fn every_field_is_validated_against_the_schema() {
        let cases: Vec<(&str, pb::Parameters, Option<pb::Parameters>)> = cairn_core::param_schema!(one_field_messages);
        assert_eq!(cases.len(), cairn_core::params::schema().len());
        for (path, bad, default) in &cases {
            let e = validate("parameters", bad).unwrap_err().to_string();
            assert!(e.starts_with(&format!("parameters.{path}:")), "{e}");
            if let Some(d) = default {
                assert!(validate("parameters", d).is_ok(), "{path}");
                assert_ne!(apply_overrides(&Params::default(), bad), Params::default(), "{path} is merged");
            }
        }
    }
}
