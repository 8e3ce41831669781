//! Errors as the one line a command prints: the error and its causes, outermost
//! first, each cause left out when an outer message already quotes it (errors that
//! embed their source's text would otherwise print it twice).

pub fn one_line(e: &anyhow::Error) -> String {
    escape_controls(&joined_causes(e))
}

/// The causes joined with `: `, each once.
fn joined_causes(e: &anyhow::Error) -> String {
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

/// The line with every control character escaped (`\u{1b}`, `\n`, `\0`): an
/// error quotes file names, tile names and request text that came from outside,
/// and a terminal would obey an escape sequence in them (retitle the window,
/// rewrite what is on screen) or a newline would split the one line.
pub fn escape_controls(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if c.is_control() {
            out.extend(c.escape_debug());
        } else {
            out.push(c);
        }
    }
    out
}

/// Exit status of a failure where a retry later can succeed without any change:
/// `--finish` before every shard is done (sysexits' `EX_TEMPFAIL`), so that a job
/// that polls for the shards can tell waiting from a real failure.
pub const EXIT_TRY_AGAIN: u8 = 75;

/// The exit status for a failure: [`EXIT_TRY_AGAIN`] or 1.
pub fn exit_status(e: &anyhow::Error) -> u8 {
    let waiting = e.chain().any(|c| {
        matches!(
            c.downcast_ref::<embedmatch_online::prep::PrepError>(),
            Some(embedmatch_online::prep::PrepError::ShardsUnfinished { .. })
        )
    });
    if waiting {
        EXIT_TRY_AGAIN
    } else {
        1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("outer: {0}")]
    struct Outer(#[from] std::io::Error);

    #[test]
    fn control_characters_in_an_error_are_escaped() {
        let e = anyhow::anyhow!("tile \u{1b}]0;pwned\u{7}x.emf\0: bad\nline");
        assert_eq!(
            one_line(&e),
            "tile \\u{1b}]0;pwned\\u{7}x.emf\\0: bad\\nline"
        );
    }

    #[test]
    fn a_quoted_cause_is_printed_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "gone");
        let e = anyhow::Error::from(Outer(io)).context("--a x");
        assert_eq!(one_line(&e), "--a x: outer: gone");
    }

    /// The libraries' errors keep their causes as sources and quote them, so the
    /// one line is the outermost message, each cause once.
    #[test]
    fn library_errors_keep_their_sources_and_print_as_before() {
        let missing = std::path::Path::new("/nonexistent/field.emf");
        let e = embedmatch_core::field::MmapField::open(missing)
            .err()
            .expect("no such field");
        let text = e.to_string();
        let e = anyhow::Error::from(e).context("--field /nonexistent/field.emf");
        assert!(e.chain().last().unwrap().is::<std::io::Error>());
        assert_eq!(
            one_line(&e),
            format!("--field /nonexistent/field.emf: {text}")
        );

        let dir = tempfile::tempdir().unwrap();
        let junk = dir.path().join("junk.safetensors");
        std::fs::write(&junk, b"not a safetensors file at all").unwrap();
        let e = embedmatch_online::prep::load_embedder(
            embedmatch_online::prep::EmbedderKind::EffnetLite0,
            Some(&junk),
            None,
            false,
        )
        .err()
        .expect("junk weights");
        assert_eq!(
            e.to_string(),
            format!(
                "embedder: {}: not a readable safetensors file (header too large)",
                junk.display()
            )
        );
        let e = anyhow::Error::from(e);
        assert_eq!(
            e.chain().count(),
            3,
            "prep error, EfficientNet error, safetensors error"
        );
        assert_eq!(one_line(&e), e.to_string());
    }
}
