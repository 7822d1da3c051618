//! Errors as people read them: the error and its causes on one line, each said once.

use std::error::Error;

/// `error: cause: its cause`, skipping a cause whose text the line already holds (a message
/// that quotes its source, `cannot read {path}: {source}`, would otherwise say it twice).
pub fn one_line(error: &(dyn Error + 'static)) -> String {
    let mut line = error.to_string();
    let mut cause = error.source();
    while let Some(c) = cause {
        let text = c.to_string();
        if !line.contains(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
        cause = c.source();
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    enum Outer {
        #[error("cannot read x.toml: {source}")]
        Quoting { source: std::io::Error },
        #[error("cannot start")]
        Plain {
            #[source]
            source: std::io::Error,
        },
    }

    fn io() -> std::io::Error {
        std::io::Error::new(std::io::ErrorKind::NotFound, "no such file")
    }

    #[test]
    fn a_cause_is_said_once_whether_or_not_the_message_quotes_it() {
        assert_eq!(
            one_line(&Outer::Quoting { source: io() }),
            "cannot read x.toml: no such file"
        );
        assert_eq!(
            one_line(&Outer::Plain { source: io() }),
            "cannot start: no such file"
        );
    }
}
