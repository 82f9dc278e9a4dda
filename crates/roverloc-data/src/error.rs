//! Errors of the data-set readers: each names the file, and the line/column and dotted field
//! where the parser or the checks can tell them.

use std::path::{Path, PathBuf};

/// Errors reading a data set.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A file or folder could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Not valid TOML, a wrong type, a missing or unknown key.
    #[error("{}: line {line}, column {column}: {message}", path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// Line (1-based; 0 when unknown).
        line: usize,
        /// Column (1-based; 0 when unknown).
        column: usize,
        /// The parser's message.
        message: String,
    },
    /// A field has an invalid value.
    #[error("{}: field `{field}`: {what}", path.display())]
    Field {
        /// The file.
        path: PathBuf,
        /// Dotted path of the field (`navcam_pair[2].joint_angles_rad`).
        field: String,
        /// What is wrong.
        what: String,
    },
    /// The rig file is invalid.
    #[error("{}: {message}", path.display())]
    Rig {
        /// The rig file.
        path: PathBuf,
        /// The rig reader's message (names the field).
        message: String,
    },
}

impl DataError {
    pub(crate) fn field(path: &Path, field: impl Into<String>, what: impl Into<String>) -> Self {
        DataError::Field {
            path: path.to_path_buf(),
            field: field.into(),
            what: what.into(),
        }
    }
}

/// Reads a text file.
pub(crate) fn read_text(path: &Path) -> Result<String, DataError> {
    std::fs::read_to_string(path).map_err(|source| DataError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Parses TOML into `T`, turning the parser's byte span into a line and column.
pub(crate) fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    path: &Path,
) -> Result<T, DataError> {
    toml::from_str(text).map_err(|e: toml::de::Error| {
        let (line, column) = e
            .span()
            .map(|s| line_column(text, s.start))
            .unwrap_or((0, 0));
        DataError::Parse {
            path: path.to_path_buf(),
            line,
            column,
            message: e.message().trim_end().replace('\n', " "),
        }
    })
}

/// 1-based line and column of byte `offset` in `text`.
pub(crate) fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..text.floor_char_boundary(offset)];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_column_counts_from_one() {
        assert_eq!(line_column("ab\ncd", 0), (1, 1));
        assert_eq!(line_column("ab\ncd", 4), (2, 2));
        assert_eq!(line_column("ab\ncd", 99), (2, 3));
    }
}
