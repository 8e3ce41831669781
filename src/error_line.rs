//! Errors as the one line a command prints: the error and its causes, outermost
//! first, each cause left out when an outer message already quotes it (errors that
//! embed their source's text would otherwise print it twice).

pub fn one_line(e: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if line.contains(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("outer: {0}")]
    struct Outer(#[from] std::io::Error);

    #[test]
    fn a_quoted_cause_is_printed_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "gone");
        let e = anyhow::Error::from(Outer(io)).context("--a x");
        assert_eq!(one_line(&e), "--a x: outer: gone");
    }
}
