//! A policy image as other tools take it (`std`): C source for a firmware
//! of one's own, and CSV for a spreadsheet or a plot.

use std::fmt::Write as _;
use std::io::Write;

use crate::image::Image;
use crate::lookup::{Actions, Nodes};

/// The image as a C array `sma_policy` with its length and CRC as macros.
/// `comment` goes into the file's opening comment, one line per line (what
/// the table is, where to place it).
pub fn c_source(img: &Image<'_>, comment: &str) -> String {
    let bytes = img.bytes();
    let mut s = String::with_capacity(bytes.len() * 6 + 512);
    s.push_str("/* SMA policy table.\n");
    for line in comment.lines() {
        s.push_str(" * ");
        s.push_str(line);
        s.push('\n');
    }
    s.push_str(" * Layout: docs/policy-format.md.\n */\n#include <stdint.h>\n\n");
    let _ = write!(
        s,
        "#define SMA_POLICY_LEN {}u\n#define SMA_POLICY_CRC32 {:#010x}u\n\n__attribute__((aligned(4))) const uint8_t sma_policy[SMA_POLICY_LEN] = {{\n",
        bytes.len(),
        img.crc32()
    );
    for line in bytes.chunks(16) {
        s.push_str("   ");
        for b in line {
            let _ = write!(s, " 0x{b:02x},");
        }
        s.push('\n');
    }
    s.push_str("};\n");
    s
}

/// The table as CSV, one row per (state cell, goal cell): strain (percent),
/// the second state value (`temperature_c` or `last_voltage_v`), the
/// history (`heating`, `major`), the goal (percent), the action index and
/// its voltage.
pub fn write_csv(w: &mut impl Write, img: &Image<'_>) -> std::io::Result<()> {
    let p = img.policy();
    let second = if img.temperature_space() {
        "temperature_c"
    } else {
        "last_voltage_v"
    };
    writeln!(
        w,
        "strain_pct,{second},heating,major,goal_pct,action,voltage_v"
    )?;
    let dirs = p.direction_cells();
    let goals = p.goal_nodes.count();
    for si in 0..p.strain_nodes.count() {
        for ti in 0..p.second_nodes.count() {
            for d in 0..dirs {
                let (heating, major) = if dirs == 1 {
                    (true, true)
                } else {
                    (d % 2 == 1, d >= 2)
                };
                for g in 0..goals {
                    let cell = ((si * p.second_nodes.count() + ti) * dirs + d) * goals + g;
                    let a = p.table.action(cell);
                    writeln!(
                        w,
                        "{:.6},{:.6},{heating},{major},{:.6},{a},{:.6}",
                        p.strain_nodes.node(si) * 100.0,
                        p.second_nodes.node(ti),
                        p.goal_nodes.node(g) * 100.0,
                        p.action_voltages_v.node(usize::from(a))
                    )?;
                }
            }
        }
    }
    Ok(())
}
