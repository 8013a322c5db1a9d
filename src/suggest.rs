//! "Did you mean": the known name closest to a mistyped one, for error messages that then list
//! every known name. Closeness is Jaro similarity above 0.7, as clap's own suggestions.

/// The known name most similar to `name`, if any is similar enough.
pub fn closest<'a>(name: &str, known: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    known
        .into_iter()
        .map(|k| (strsim::jaro(name, k), k))
        .filter(|(similarity, k)| *similarity > 0.7 && *k != name)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, k)| k)
}

/// `"; did you mean `x`?"` for the closest known name, or nothing.
pub fn hint<'a>(name: &str, known: impl IntoIterator<Item = &'a str>) -> String {
    closest(name, known)
        .map(|k| format!("; did you mean `{k}`?"))
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn typos_get_the_likely_name_and_strangers_none() {
        let envs = ["hopper", "hopper-hard", "walker2d", "mine", "recsim"];
        assert_eq!(closest("hoper", envs), Some("hopper"));
        assert_eq!(closest("recsm", envs), Some("recsim"));
        assert_eq!(closest("zzz", envs), None);
        assert_eq!(hint("gama", ["gamma", "tau"]), "; did you mean `gamma`?");
        assert_eq!(hint("qqqq", ["gamma", "tau"]), "");
    }
}
