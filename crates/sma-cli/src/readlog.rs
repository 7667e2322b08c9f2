//! Reading session logs back: MCAP from `--log`, or a CSV.

mod session;

pub use session::SessionLog;

use std::collections::HashMap;
use std::path::Path;

use crate::error::CliError;

/// `path`'s bytes, refused past a limit without reading further (one
/// implementation, the session's: config files are read there too).
pub use sma_session::config::read_bounded;

/// Largest CSV record read, bytes (256 MiB: hours of 1 kHz samples).
pub const MAX_CSV_BYTES: u64 = 256 << 20;

/// The numeric columns of a CSV with a header line: each of `required`
/// (missing: an error naming it), and each of `optional` that is present.
/// Parsed by the `csv` crate (quoted fields, CRLF line ends, a UTF-8 byte
/// order mark; cells trimmed; blank lines skipped). A cell that is not a
/// finite number, or a row too short to have it, is an error naming the
/// file, the line, the column and the cell.
pub fn read_csv(
    path: &Path,
    required: &[&str],
    optional: &[&str],
) -> Result<HashMap<String, Vec<f64>>, CliError> {
    let bytes = read_bounded(path, MAX_CSV_BYTES, "CSV file")
        .map_err(|e| CliError::Usage(format!("{}: {e}", path.display())))?;
    if let Err(e) = std::str::from_utf8(&bytes) {
        return Err(CliError::Usage(format!(
            "{}: not UTF-8 text: {e}",
            path.display()
        )));
    }
    let bad =
        |e: csv::Error| CliError::Usage(format!("{}: not a readable CSV: {e}", path.display()));
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        // A short row is reported by the column it lacks, below.
        .flexible(true)
        .from_reader(bytes.as_slice());
    let header: Vec<String> = reader
        .headers()
        .map_err(bad)?
        .iter()
        .map(str::to_string)
        .collect();
    let mut wanted = Vec::new();
    for (name, needed) in required
        .iter()
        .map(|n| (n, true))
        .chain(optional.iter().map(|n| (n, false)))
    {
        match header.iter().position(|h| h == name) {
            Some(i) => wanted.push((*name, i)),
            None if needed => {
                return Err(CliError::Usage(format!(
                    "{}: no `{name}` column in the header {header:?}",
                    path.display()
                )));
            }
            None => {}
        }
    }
    let mut out: HashMap<String, Vec<f64>> = wanted
        .iter()
        .map(|(n, _)| (n.to_string(), Vec::new()))
        .collect();
    for record in reader.records() {
        let record = record.map_err(bad)?;
        if record.iter().all(str::is_empty) {
            continue;
        }
        for &(name, i) in &wanted {
            let cell = record.get(i);
            let v = cell
                .and_then(|c| c.parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    let what = match cell {
                        Some(c) => format!("{c:?} is not a finite number"),
                        None => format!("missing (the row has {} cells)", record.len()),
                    };
                    CliError::Usage(format!(
                        "{}: line {}: column `{name}` (column {}): {what}",
                        path.display(),
                        physical_line(&bytes, record.position()),
                        i + 1
                    ))
                })?;
            out.get_mut(name)
                .expect("every wanted column has a vector")
                .push(v);
        }
    }
    Ok(out)
}

/// The line of `bytes` (from 1) that holds the record at `position`.
/// csv counts every line feed it has read (quoted ones too) but puts a
/// record's position where the blank lines before it begin, so the blank
/// lines from there are added. Only that run is read, never the text before
/// it (counting that for every record made reading a CSV quadratic).
fn physical_line(bytes: &[u8], position: Option<&csv::Position>) -> u64 {
    let Some(p) = position else { return 0 };
    let from = usize::try_from(p.byte())
        .unwrap_or(usize::MAX)
        .min(bytes.len());
    p.line().saturating_add(blank_lines(&bytes[from..]))
}

/// How many line feeds `rest` starts with, among carriage returns.
fn blank_lines(rest: &[u8]) -> u64 {
    let run = rest.iter().take_while(|&&b| b == b'\n' || b == b'\r');
    run.filter(|&&b| b == b'\n').count() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn csv_file(text: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join("rec.csv");
        std::fs::write(&path, text).expect("write");
        (dir, path)
    }

    #[test]
    fn a_csv_is_read_by_column_name_with_quotes_crlf_and_blank_lines() {
        let (_dir, path) = csv_file(
            "\u{feff}t_s,\"temperature_c\", strain_pct\r\n0, 20.5 ,0.1\r\n\r\n1,\"21.25\",0.2\r\n",
        );
        let c = read_csv(&path, &["temperature_c"], &["t_s", "voltage_v"]).expect("read");
        assert_eq!(c["temperature_c"], [20.5, 21.25]);
        assert_eq!(c["t_s"], [0.0, 1.0]);
        assert!(!c.contains_key("voltage_v"), "absent optional column");
        assert!(!c.contains_key("strain_pct"), "not asked for");
    }

    /// A long record with blank lines (LF and CRLF) and a quoted cell over
    /// two lines: a bad cell near its end is named by its physical line.
    /// Each record's line was once counted from the start of the file
    /// (quadratic: this test ran over 5 minutes in a debug build, 2 s now).
    #[test]
    fn a_bad_cell_deep_in_a_long_csv_is_named_by_its_physical_line() {
        const ROWS: usize = 200_000;
        let mut text = String::from("t_s,note,temperature_c\n");
        let mut line = 2;
        let mut bad_line = 0;
        for i in 0..ROWS {
            match i % 1000 {
                7 => {
                    text.push_str("\r\n\n");
                    line += 2;
                }
                8 => {
                    text.push_str(&format!("{i},\"two\nlines\",20\n"));
                    line += 2;
                    continue;
                }
                _ => {}
            }
            if i == ROWS - 3 {
                text.push_str(&format!("{i},x,hot\r\n"));
                bad_line = line;
            } else {
                text.push_str(&format!("{i},x,20.5\n"));
            }
            line += 1;
        }
        let (_dir, path) = csv_file(&text);
        let e = read_csv(&path, &["temperature_c"], &["t_s"]).expect_err("a bad cell");
        let want = format!("line {bad_line}: column `temperature_c` (column 3): \"hot\"");
        assert!(e.to_string().contains(&want), "{want:?} not in {e}");
        let good = text.replace(",hot", ",21");
        std::fs::write(&path, good).expect("write");
        let c = read_csv(&path, &["temperature_c"], &["t_s"]).expect("read");
        assert_eq!(c["temperature_c"].len(), ROWS);
        assert_eq!(c["t_s"][ROWS - 1], (ROWS - 1) as f64);
    }

    #[test]
    fn blank_lines_count_the_line_feeds_of_the_run_only() {
        assert_eq!(blank_lines(b"\r\n\n\r\nx\n\n"), 3);
        assert_eq!(blank_lines(b"x\n"), 0);
        assert_eq!(blank_lines(b""), 0);
    }

    #[test]
    fn a_bad_csv_is_refused_naming_file_line_column_and_cell() {
        for (text, needles) in [
            (
                "t_s,voltage_v\n0,1\n",
                &["rec.csv", "no `temperature_c` column", "voltage_v"][..],
            ),
            (
                "t_s,temperature_c\n0,20\n1,hot\n",
                &[
                    "rec.csv",
                    "line 3",
                    "`temperature_c`",
                    "column 2",
                    "\"hot\"",
                ][..],
            ),
            (
                "t_s,temperature_c\n0,20\n\n1,inf\n",
                &["rec.csv", "line 4", "\"inf\"", "finite"][..],
            ),
            (
                "t_s,temperature_c\n0,20\n1\n",
                &["rec.csv", "line 3", "`temperature_c`", "missing", "1 cells"][..],
            ),
        ] {
            let (_dir, path) = csv_file(text);
            let e = match read_csv(&path, &["temperature_c"], &["t_s"]) {
                Ok(c) => panic!("{text:?} accepted: {:?}", c),
                Err(e) => e.to_string(),
            };
            for n in needles {
                assert!(e.contains(n), "{n:?} not in {e:?} (input {text:?})");
            }
        }
        let (_dir, path) = csv_file("temperature_c\n\u{ff}\n");
        std::fs::write(&path, b"temperature_c\n\xff\n").expect("write");
        let e = read_csv(&path, &["temperature_c"], &[]).expect_err("not UTF-8");
        assert!(e.to_string().contains("not UTF-8"), "{e}");
    }
}
