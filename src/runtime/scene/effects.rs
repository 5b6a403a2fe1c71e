//! `[effects.*]`: one optional table per effect (docs/math.md §6), each defined next to the
//! code that runs it (its pass's `table.rs`, or the simulation's for wind) and listed once
//! in the registry (`passes/list.rs`). An absent table means the effect does not exist for
//! this scene (no pass, no resource, no per-frame work).

use super::table::{Context, Invalid, Table};
use serde::Deserialize;
use std::path::PathBuf;

macro_rules! effects_spec {
    (
        passes: [$($key:ident $id:ident $table:path,)*],
        riders: [$($rkey:ident $rtable:path,)*],
    ) => {
        /// The scene effects asked for; every field is an `[effects.X]` table.
        #[derive(Deserialize, Clone, Debug, PartialEq, Default)]
        #[serde(deny_unknown_fields)]
        pub struct EffectsSpec {
            $(
                #[serde(default)]
                pub $key: Option<$table>,
            )*
            $(
                #[serde(default)]
                pub $rkey: Option<$rtable>,
            )*
        }

        impl EffectsSpec {
            /// Checks every table given, in the registry's order.
            pub(super) fn validate(&self, ctx: &Context) -> Result<(), Invalid> {
                $( if let Some(t) = &self.$key { t.validate(ctx)?; } )*
                $( if let Some(t) = &self.$rkey { t.validate(ctx)?; } )*
                Ok(())
            }

            /// The paths every table given names.
            pub(super) fn paths_mut(&mut self) -> Vec<&mut PathBuf> {
                let mut v = Vec::new();
                $( if let Some(t) = &mut self.$key { v.extend(t.paths_mut()); } )*
                $( if let Some(t) = &mut self.$rkey { v.extend(t.paths_mut()); } )*
                v
            }

            /// The dotted keys of every table's fixed-length arrays, with their lengths.
            pub(super) fn fixed_arrays() -> Vec<(String, usize)> {
                let mut v = Vec::new();
                $(
                    for (k, n) in <$table as Table>::FIXED_ARRAYS {
                        v.push((format!("effects.{}.{k}", stringify!($key)), *n));
                    }
                )*
                $(
                    for (k, n) in <$rtable as Table>::FIXED_ARRAYS {
                        v.push((format!("effects.{}.{k}", stringify!($rkey)), *n));
                    }
                )*
                v
            }
        }
    };
}

crate::runtime::passes::list::effects!(effects_spec);
