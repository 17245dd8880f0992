//! What the subcommands' arguments share: value checks clap runs while parsing, so a bad value
//! is refused with clap's message (naming the flag and the range) before anything starts.

/// A clap value parser for a number in `lo..=hi`.
pub fn in_range(lo: f64, hi: f64) -> impl Fn(&str) -> Result<f64, String> + Clone + Send + Sync {
    move |text| {
        let v: f64 = text
            .parse()
            .map_err(|_| format!("{text:?} is not a number"))?;
        if (lo..=hi).contains(&v) {
            Ok(v)
        } else {
            Err(format!("{v} is out of range; allowed {lo}..={hi}"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn in_range_names_the_value_and_the_range() {
        let p = in_range(0.1, 5.0);
        assert_eq!(p("2.5"), Ok(2.5));
        assert_eq!(p("5"), Ok(5.0));
        assert_eq!(p("7").unwrap_err(), "7 is out of range; allowed 0.1..=5");
        assert_eq!(p("x").unwrap_err(), "\"x\" is not a number");
        assert!(p("NaN").is_err());
    }
}
