//! Standalone runs against the test vectors of `docs/standalone.md`,
//! read from the page itself, and the images the table checks send.

use super::Suite;
use super::defs::*;
use crate::protocol::{ErrorCode, MAX_CHUNK, Request, Response, RunReport, capability, table_crc};

/// The page whose images and vectors the checks use.
const DOC: &str = include_str!("../../../../docs/standalone.md");

/// The voltage held just before a run, V.
const RESET_V: f32 = 1e-6;

/// Device seconds at 0 V before a run, so that it starts from rest.
const REST_S: f64 = 30.0;

/// The image `name` of `docs/standalone.md` (an `image NAME (N bytes)`
/// block: 16 hex bytes a line).
pub fn image(name: &str) -> Vec<u8> {
    let head = format!("image {name} (");
    let mut lines = DOC.lines().skip_while(|l| !l.starts_with(&head));
    lines
        .next()
        .unwrap_or_else(|| panic!("docs/standalone.md has no image {name}"));
    lines
        .take_while(|l| l.contains(": "))
        .flat_map(|l| {
            l.split_once(": ")
                .map_or("", |(_, hex)| hex)
                .split_whitespace()
        })
        .map(|b| u8::from_str_radix(b, 16).expect("docs/standalone.md: hex bytes"))
        .collect()
}

/// The first decision of vector `name`: its table, the run's goal,
/// tolerance, the voltage held after the first action (the last one the
/// line lists: a plain hold's, or a fast move's after its forcing) and
/// the device time from the run's start to its second decision, µs.
#[derive(Debug, Clone, PartialEq)]
pub struct FirstMove {
    /// The image in slot A.
    pub table: String,
    /// `RunToGoal.goal_strain`.
    pub goal: f32,
    /// `RunToGoal.tolerance`.
    pub tolerance: f32,
    /// The voltage held when the first action ends, V.
    pub hold_v: f32,
    /// From the run's start to the next decision, µs.
    pub action_us: u64,
}

fn word_after<T: std::str::FromStr>(line: &str, key: &str) -> Option<T> {
    let mut w = line.split_whitespace();
    w.position(|x| x == key)?;
    w.next()?.parse().ok()
}

fn bad(name: &str) -> ! {
    panic!("docs/standalone.md: vector {name} has no first move")
}

/// The first move of vector `name` in `docs/standalone.md`.
pub fn first_move(name: &str) -> FirstMove {
    let head = format!("vector {name}");
    let block: Vec<&str> = DOC
        .lines()
        .skip_while(|l| *l != head)
        .take_while(|l| !l.starts_with("```"))
        .collect();
    let table = block
        .iter()
        .find_map(|l| l.strip_prefix("table "))
        .unwrap_or_else(|| bad(name));
    let run = block
        .iter()
        .find(|l| l.starts_with("run "))
        .unwrap_or_else(|| bad(name));
    let mut samples = block.iter().filter(|l| l.starts_with("sample "));
    let first = samples.next().unwrap_or_else(|| bad(name));
    let second = samples.next().unwrap_or_else(|| bad(name));
    let (inputs, outputs) = first.split_once("->").unwrap_or_else(|| bad(name));
    let last = outputs.rsplit(',').next().unwrap_or_else(|| bad(name));
    let hold_v = last.split_whitespace().next().and_then(|v| v.parse().ok());
    let t0: Option<u64> = word_after(inputs, "at");
    let t1: Option<u64> = word_after(second.split_once("->").map_or(*second, |(a, _)| a), "at");
    match (
        word_after(run, "goal"),
        word_after(run, "tolerance"),
        hold_v,
        t0,
        t1,
    ) {
        (Some(goal), Some(tolerance), Some(hold_v), Some(t0), Some(t1)) => FirstMove {
            table: table.to_string(),
            goal,
            tolerance,
            hold_v,
            action_us: t1 - t0,
        },
        _ => bad(name),
    }
}

/// The standalone checks (with `--allow-power`, on a device with tables
/// and a position transducer).
pub(super) async fn run(s: &mut Suite<'_>) -> std::io::Result<()> {
    let all = [&RUN_BAD_VALUE, &STANDALONE_PLAIN, &STANDALONE_FAST];
    if !s.power(&all) || !s.capable(capability::POLICY_TABLE, &all) {
        return Ok(());
    }
    let run = |goal_strain, tolerance| Request::RunToGoal {
        goal_strain,
        tolerance,
        max_actions: 1,
    };
    let (ok, ev) = s
        .refused(
            &[
                run(f32::NAN, 0.0005),
                run(0.02, 0.0),
                run(0.02, f32::NAN),
                run(0.02, -0.01),
            ],
            ErrorCode::BadValue,
        )
        .await?;
    s.record(&RUN_BAD_VALUE, ok, ev);
    for (def, vector) in [
        (&STANDALONE_PLAIN, "plain-run"),
        (&STANDALONE_FAST, "fast-run"),
    ] {
        first_action(s, def, &first_move(vector)).await?;
        s.go_on()?;
    }
    Ok(())
}

/// Flashes `image`; the evidence if it did not become active.
async fn flash(s: &mut Suite<'_>, image: &[u8]) -> std::io::Result<Option<String>> {
    let begin = s
        .ask(&Request::TableBegin {
            length: image.len() as u32,
            crc32: table_crc(image),
        })
        .await?;
    if !begin.reply.is_ack(begin.seq) {
        return Ok(Some(begin.line));
    }
    for (i, chunk) in image.chunks(MAX_CHUNK).enumerate() {
        let ex = s
            .ask(&Request::TableChunk {
                offset: (i * MAX_CHUNK) as u32,
                data: chunk,
            })
            .await?;
        if !ex.reply.is_ack(ex.seq) {
            return Ok(Some(ex.line));
        }
    }
    let commit = s.ask(&Request::TableCommit).await?;
    Ok(match commit.reply.under(commit.seq) {
        Some(Response::Table(_)) => None,
        _ => Some(commit.line),
    })
}

/// One action of a run of `vector`'s table from rest.
async fn first_action(s: &mut Suite<'_>, def: &Def, vector: &FirstMove) -> std::io::Result<()> {
    let img = image(&vector.table);
    if let Some(why) = flash(s, &img).await? {
        s.record(
            def,
            false,
            format!("the table {} was not taken: {why}", vector.table),
        );
        return Ok(());
    }
    s.ask(&Request::SetVoltage { voltage_v: 0.0 }).await?;
    let every = std::time::Duration::from_millis(u64::from(s.info.limits.watchdog_ms / 4).max(1));
    let rest = s.wall(REST_S);
    s.rest(rest, every).await?;
    // A hold of 1 µV after the 0 V ones puts the history where a reset
    // does (heating, major: docs/standalone.md, "The device's state"),
    // the state the vectors start from, with no current to speak of.
    s.ask(&Request::SetVoltage { voltage_v: RESET_V }).await?;
    let at_rest = s.ask(&Request::ReadSample).await?;
    if !at_rest
        .reply
        .sample(at_rest.seq)
        .is_some_and(|x| x.strain.is_finite())
    {
        s.skip(
            def,
            format!("no strain to close the loop on: {}", at_rest.line),
        );
        return Ok(());
    }
    let request = Request::RunToGoal {
        goal_strain: vector.goal,
        tolerance: vector.tolerance,
        max_actions: 1,
    };
    let seq = s.next_seq();
    s.link.send(seq, &request).await?;
    let wait = s.wall(vector.action_us as f64 * 1e-6 * 2.0) + s.link.timeout();
    let reply = s.await_reply(seq, wait).await?;
    s.ask(&Request::SetVoltage { voltage_v: 0.0 }).await?;
    let report: Option<RunReport> = match reply.under(seq) {
        Some(Response::Run(r)) => Some(*r),
        _ => None,
    };
    let ok = report.is_some_and(|r| {
        r.actions == 1
            && r.sample.commanded_v == vector.hold_v
            && r.sample.time_us.checked_sub(r.started_us) == Some(vector.action_us)
    });
    s.record(
        def,
        ok,
        format!(
            "{} flashed; {REST_S} s at 0 V, then {RESET_V} V; {}; sent {request:?} → got {reply}: expected 1 action, {} V held at its end, {} µs after the start ({})",
            vector.table,
            at_rest.line,
            vector.hold_v,
            vector.action_us,
            match report {
                Some(r) => format!(
                    "got {} V, {:?} µs",
                    r.sample.commanded_v,
                    r.sample.time_us.checked_sub(r.started_us)
                ),
                None => "no report".into(),
            }
        ),
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_vectors_first_moves_read_from_the_page() {
        let plain = first_move("plain-run");
        assert_eq!(plain.table, "plain-v2");
        assert_eq!((plain.goal, plain.tolerance), (0.02, 0.0005));
        assert_eq!((plain.hold_v, plain.action_us), (2.2, 15_000_000));
        let fast = first_move("fast-run");
        assert_eq!((fast.hold_v, fast.action_us), (2.2, 1_364_564));
        assert_eq!(image("plain-v2").len(), 348);
    }
}
