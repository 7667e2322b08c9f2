//! The table of checks in `docs/protocol.md` ("Building your own device")
//! is the suite's (`sma_daq::conformance::ALL`): the same names in the same
//! order, each with its section of the page (which must exist), whether it
//! needs `--allow-power`, and its promise, word for word.

use sma_daq::conformance::ALL;

const DOC: &str = include_str!("../../../docs/protocol.md");

/// The rows of the section's table: check, section, power, promise.
fn rows() -> Vec<[String; 4]> {
    let section = DOC
        .split("## Building your own device")
        .nth(1)
        .expect("docs/protocol.md has the section");
    section
        .lines()
        .filter(|l| l.starts_with("| `"))
        .map(|l| {
            let cells: Vec<String> = l
                .trim_matches('|')
                .split(" | ")
                .map(|c| c.trim().to_string())
                .collect();
            assert_eq!(cells.len(), 4, "{l}");
            [
                cells[0].trim_matches('`').to_string(),
                cells[1].clone(),
                cells[2].clone(),
                cells[3].clone(),
            ]
        })
        .collect()
}

#[test]
fn the_table_of_checks_is_the_suites() {
    let rows = rows();
    let names: Vec<&str> = rows.iter().map(|r| r[0].as_str()).collect();
    let suite: Vec<&str> = ALL.iter().map(|d| d.name).collect();
    assert_eq!(names, suite, "docs/protocol.md's table against the suite");
    for (row, def) in rows.iter().zip(ALL) {
        assert_eq!(
            row[1],
            def.section.replace('`', ""),
            "{}'s section",
            def.name
        );
        assert_eq!(row[2] == "yes", def.power, "{}'s --allow-power", def.name);
        assert_eq!(row[3], def.promise, "{}'s promise", def.name);
    }
}

#[test]
fn every_section_a_check_names_is_a_heading_of_the_page() {
    for def in ALL {
        let heading = format!("\n## {}\n", def.section);
        assert!(
            DOC.contains(&heading),
            "{}: no section {:?}",
            def.name,
            def.section
        );
    }
}

#[test]
fn names_are_unique() {
    let mut names: Vec<&str> = ALL.iter().map(|d| d.name).collect();
    names.sort_unstable();
    let n = names.len();
    names.dedup();
    assert_eq!(names.len(), n);
}
