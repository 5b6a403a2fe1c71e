//! The memory budget: a whole extract or render is sized before any work starts, and
//! refused with what it would need when that is above the budget. Every count, resolution
//! and size taken from input is multiplied out in `u128`/`f64`, so no estimate overflows.

use std::fmt;

/// The budget by default: this share of the machine's physical memory.
pub const DEFAULT_SHARE: f64 = 0.5;
/// Used when the machine's memory cannot be read (not Linux, or no /proc).
pub const FALLBACK_BYTES: u64 = 8 << 30;

/// A size in bytes, printed in binary units.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Bytes(pub u64);

impl fmt::Display for Bytes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let b = self.0 as f64;
        let units = [("TiB", 40), ("GiB", 30), ("MiB", 20), ("KiB", 10)];
        for (name, shift) in units {
            let u = (1u64 << shift) as f64;
            if b >= u {
                return write!(f, "{:.1} {name}", b / u);
            }
        }
        write!(f, "{} bytes", self.0)
    }
}

/// A number as a message shows it: as Rust writes it, except far from 1, where it goes in
/// scientific notation (1e308 is "1e308", not its 309 digits).
pub struct Number(pub f64);

impl std::fmt::Display for Number {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let a = self.0.abs();
        if self.0.is_finite() && (a >= 1e15 || (a != 0.0 && a < 1e-6)) {
            write!(f, "{:e}", self.0)
        } else {
            write!(f, "{}", self.0)
        }
    }
}

/// Parses `4G`, `512M`, `1.5GiB`, `2048k`, or a plain number of bytes. Units are binary
/// (K = 1024), as memory is counted.
pub fn parse_size(s: &str) -> Result<Bytes, String> {
    let t = s.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(t.len());
    let (num, unit) = t.split_at(split);
    let bad = || format!("\"{s}\": expected a size such as 4G, 512M or 1.5GiB");
    let v: f64 = num.parse().map_err(|_| bad())?;
    let shift = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 0,
        "k" | "kb" | "kib" => 10,
        "m" | "mb" | "mib" => 20,
        "g" | "gb" | "gib" => 30,
        "t" | "tb" | "tib" => 40,
        _ => return Err(bad()),
    };
    let bytes = v * (1u64 << shift) as f64;
    if bytes.is_finite() && bytes < 1.0 {
        return Err(format!(
            "\"{s}\": a budget of no memory refuses every job; give a size such as 4G, 512M or 1.5GiB"
        ));
    }
    if !(bytes.is_finite() && bytes < u64::MAX as f64) {
        return Err(bad());
    }
    Ok(Bytes(bytes as u64))
}

/// The machine's physical memory (Linux: `MemTotal` of /proc/meminfo).
pub fn machine_memory() -> Option<Bytes> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(Bytes(kib.saturating_mul(1024)))
}

/// [`DEFAULT_SHARE`] of the machine's memory.
pub fn default_budget() -> Bytes {
    machine_memory()
        .map(|m| Bytes((m.0 as f64 * DEFAULT_SHARE) as u64))
        .unwrap_or(Bytes(FALLBACK_BYTES))
}

/// A run's estimated peak memory, with the parts that make it up (for the message).
#[derive(Clone, Debug, Default)]
pub struct Estimate {
    pub parts: Vec<(String, f64)>,
}

impl Estimate {
    pub fn add(&mut self, what: impl Into<String>, bytes: f64) -> &mut Self {
        self.parts.push((what.into(), bytes.max(0.0)));
        self
    }

    pub fn total(&self) -> f64 {
        self.parts.iter().map(|(_, b)| b).sum()
    }

    /// `Err` with a message naming the need, its largest parts and the budget.
    pub fn check(&self, budget: Bytes, run: &str) -> Result<(), String> {
        let total = self.total();
        if total <= budget.0 as f64 {
            return Ok(());
        }
        let mut parts = self.parts.clone();
        parts.sort_by(|a, b| b.1.total_cmp(&a.1));
        let list: Vec<String> = parts
            .iter()
            .take(3)
            .map(|(w, b)| format!("{w} {}", Bytes(b.min(u64::MAX as f64) as u64)))
            .collect();
        Err(format!(
            "{run} would need about {} of memory ({}), above the budget of {budget}; \
             raise --memory-budget if the machine has it, or make the job smaller",
            Bytes(total.min(u64::MAX as f64) as u64),
            list.join(", ")
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_far_from_one_are_written_short() {
        assert_eq!(Number(1e308).to_string(), "1e308");
        assert_eq!(Number(-2.5e20).to_string(), "-2.5e20");
        assert_eq!(Number(3e-9).to_string(), "3e-9");
        assert_eq!(Number(65536.0).to_string(), "65536");
        assert_eq!(Number(0.0).to_string(), "0");
        assert_eq!(Number(f64::NAN).to_string(), "NaN");
        assert_eq!(Number(f64::INFINITY).to_string(), "inf");
    }

    #[test]
    fn sizes_parse_in_binary_units() {
        assert_eq!(parse_size("4G").unwrap(), Bytes(4 << 30));
        assert_eq!(parse_size("512M").unwrap(), Bytes(512 << 20));
        assert_eq!(parse_size("1.5GiB").unwrap(), Bytes(3 << 29));
        assert_eq!(parse_size("100").unwrap(), Bytes(100));
        for bad in ["", "G", "-1G", "1X", "nan", "1e400"] {
            assert!(parse_size(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn an_estimate_above_the_budget_names_its_largest_part() {
        let mut e = Estimate::default();
        e.add("frames", 3e9).add("table", 1e6);
        let msg = e.check(Bytes(1 << 30), "this extract").unwrap_err();
        assert!(msg.contains("frames 2.8 GiB"), "{msg}");
        assert!(e.check(Bytes(4 << 30), "x").is_ok());
    }
}
