//! Table transfer (protocol.md, "Policy tables and standalone runs"):
//! chunk order, the CRC, a transfer cut half way.

use super::defs::*;
use super::{Suite, standalone};
use crate::protocol::{ErrorCode, MAX_CHUNK, Request, Response, TableInfo, capability, table_crc};

/// The checks after `table-verify`, skipped together.
const AFTER_VERIFY: [&Def; 6] = [
    &TABLE_BEGIN_RANGE,
    &TABLE_NO_TRANSFER,
    &TABLE_TRANSFER,
    &TABLE_CHUNK_RULES,
    &TABLE_BAD_CRC,
    &TABLE_CUT,
];

/// The active table as `TableVerify` says (`None`: `NoTable`), whether
/// the device answered either, and the exchange.
pub(super) async fn active(
    s: &mut Suite<'_>,
) -> std::io::Result<(Option<TableInfo>, bool, String)> {
    let ex = s.ask(&Request::TableVerify).await?;
    Ok(match ex.reply.under(ex.seq) {
        Some(Response::Table(i)) => (Some(*i), true, ex.line),
        Some(Response::Error(ErrorCode::NoTable)) => (None, true, ex.line),
        _ => (None, false, ex.line),
    })
}

/// Sends `image[from..to]` in chunks of up to 128 bytes; whether every one
/// was acknowledged, and the evidence (the first refusal, if any).
async fn chunks(
    s: &mut Suite<'_>,
    image: &[u8],
    from: usize,
    to: usize,
) -> std::io::Result<(bool, String)> {
    let mut offset = from;
    let mut n = 0;
    while offset < to {
        let end = (offset + MAX_CHUNK).min(to);
        let ex = s
            .ask(&Request::TableChunk {
                offset: offset as u32,
                data: &image[offset..end],
            })
            .await?;
        if !ex.reply.is_ack(ex.seq) {
            return Ok((false, format!("chunk at {offset}: {}", ex.line)));
        }
        n += 1;
        offset = end;
    }
    Ok((
        true,
        format!("{n} chunk(s) of bytes {from}..{to} acknowledged"),
    ))
}

/// `TableBegin` for `image` announcing `crc32`: whether it was taken.
async fn begin(s: &mut Suite<'_>, image: &[u8], crc32: u32) -> std::io::Result<(bool, String)> {
    let ex = s
        .ask(&Request::TableBegin {
            length: image.len() as u32,
            crc32,
        })
        .await?;
    Ok((ex.reply.is_ack(ex.seq), ex.line))
}

/// The table checks; no transfer is left in progress after them.
pub(super) async fn run(s: &mut Suite<'_>) -> std::io::Result<()> {
    if s.info.capabilities & capability::POLICY_TABLE == 0 {
        let ex = s.ask(&Request::TableVerify).await?;
        s.record(
            &TABLE_VERIFY,
            ex.reply.is_error(ex.seq, ErrorCode::Unsupported),
            ex.line,
        );
        s.capable(capability::POLICY_TABLE, &AFTER_VERIFY);
        return Ok(());
    }
    let (old, answered, line) = active(s).await?;
    s.record(&TABLE_VERIFY, answered, line);
    let (ok, ev) = s
        .refused(
            &[
                Request::TableBegin {
                    length: 0,
                    crc32: 0,
                },
                Request::TableBegin {
                    length: u32::MAX,
                    crc32: 0,
                },
            ],
            ErrorCode::BadValue,
        )
        .await?;
    s.record(&TABLE_BEGIN_RANGE, ok, ev);
    s.ask(&Request::Hello).await?;
    let (ok, ev) = s
        .refused(
            &[
                Request::TableChunk {
                    offset: 0,
                    data: &[1, 2, 3],
                },
                Request::TableCommit,
            ],
            ErrorCode::Sequence,
        )
        .await?;
    s.record(&TABLE_NO_TRANSFER, ok, format!("after a Hello: {ev}"));
    let image = standalone::image("plain-v2");
    let Some(current) = transfer(s, &image, old).await? else {
        for d in &AFTER_VERIFY[3..] {
            s.skip(d, "no table transferred to keep active");
        }
        return Ok(());
    };
    chunk_rules(s, &image, current).await?;
    bad_crc(s, &image, current).await?;
    cut(s, &image, current).await
}

/// `table-transfer`: the active table after it.
async fn transfer(
    s: &mut Suite<'_>,
    image: &[u8],
    old: Option<TableInfo>,
) -> std::io::Result<Option<TableInfo>> {
    let (began, b) = begin(s, image, table_crc(image)).await?;
    let (sent, c) = chunks(s, image, 0, image.len()).await?;
    let commit = s.ask(&Request::TableCommit).await?;
    let info = match commit.reply.under(commit.seq) {
        Some(Response::Table(i)) => Some(*i),
        _ => None,
    };
    let (now, _, v) = active(s).await?;
    let tail: [u8; 4] = image[image.len() - 4..].try_into().expect("4 bytes");
    let ok = began
        && sent
        && info.is_some_and(|i| {
            i.length == image.len() as u32
                && i.crc32 == u32::from_le_bytes(tail)
                && old.is_none_or(|o| i.generation > o.generation)
        })
        && now == info;
    s.record(
        &TABLE_TRANSFER,
        ok,
        format!(
            "docs/standalone.md's plain-v2 ({} bytes): {b}; {c}; {}; {v} (before: {old:?})",
            image.len(),
            commit.line
        ),
    );
    Ok(if ok { info } else { None })
}

/// `table-chunk-rules`, on a transfer then abandoned.
async fn chunk_rules(s: &mut Suite<'_>, image: &[u8], current: TableInfo) -> std::io::Result<()> {
    let (mut ok, mut ev) = begin(s, image, table_crc(image)).await?;
    let chunk = |offset: usize, len: usize| Request::TableChunk {
        offset: offset as u32,
        data: &image[offset..offset + len],
    };
    let big = vec![0u8; MAX_CHUNK + 1];
    let cases: [(Request<'_>, Option<ErrorCode>); 6] = [
        (chunk(0, 100), None),
        (chunk(0, 100), None),
        (chunk(150, 10), Some(ErrorCode::Sequence)),
        (chunk(50, 100), Some(ErrorCode::Sequence)),
        (chunk(100, 0), Some(ErrorCode::BadValue)),
        (
            Request::TableChunk {
                offset: 100,
                data: &big,
            },
            Some(ErrorCode::BadValue),
        ),
    ];
    let labels = [
        "the first 100 bytes",
        "the same again",
        "a gap (offset 150)",
        "an overlap (offset 50)",
        "an empty chunk",
        "129 bytes",
    ];
    for ((r, want), label) in cases.iter().zip(labels) {
        let ex = s.ask(r).await?;
        ok &= match want {
            None => ex.reply.is_ack(ex.seq),
            Some(code) => ex.reply.is_error(ex.seq, *code),
        };
        let shown = match r {
            Request::TableChunk { offset, data } => {
                format!("TableChunk at {offset}, {} bytes", data.len())
            }
            other => format!("{other:?}"),
        };
        ev.push_str(&format!("; {label}: sent {shown} → got {}", ex.reply));
    }
    // Up to 10 bytes before the end, then 11 bytes.
    let near = image.len() - 10;
    let (sent, c) = chunks(s, image, 100, near).await?;
    let past = s
        .ask(&Request::TableChunk {
            offset: near as u32,
            data: &big[..11],
        })
        .await?;
    ok &= sent && past.reply.is_error(past.seq, ErrorCode::BadValue);
    ev.push_str(&format!(
        "; {c}; one byte past the length: sent TableChunk at {near}, 11 bytes → got {}",
        past.reply
    ));
    s.ask(&Request::Hello).await?;
    let (now, _, v) = active(s).await?;
    ok &= now == Some(current);
    s.record(&TABLE_CHUNK_RULES, ok, format!("{ev}; after a Hello: {v}"));
    Ok(())
}

/// `table-bad-crc`: every byte sent, the wrong CRC announced.
async fn bad_crc(s: &mut Suite<'_>, image: &[u8], current: TableInfo) -> std::io::Result<()> {
    let wrong = table_crc(image) ^ 1;
    let (began, b) = begin(s, image, wrong).await?;
    let (sent, c) = chunks(s, image, 0, image.len()).await?;
    let commit = s.ask(&Request::TableCommit).await?;
    let (now, _, v) = active(s).await?;
    s.record(
        &TABLE_BAD_CRC,
        began
            && sent
            && commit.reply.is_error(commit.seq, ErrorCode::BadTable)
            && now == Some(current),
        format!("{b}; {c}; {}; {v}", commit.line),
    );
    Ok(())
}

/// `table-cut`: half the chunks, then a new host's `Hello`.
async fn cut(s: &mut Suite<'_>, image: &[u8], current: TableInfo) -> std::io::Result<()> {
    let (began, b) = begin(s, image, table_crc(image)).await?;
    let half = (image.len() / 2 / MAX_CHUNK).max(1) * MAX_CHUNK;
    let (sent, c) = chunks(s, image, 0, half).await?;
    let hello = s.ask(&Request::Hello).await?;
    let (rest_refused, r) = s
        .refused(
            &[
                Request::TableChunk {
                    offset: half as u32,
                    data: &image[half..(half + MAX_CHUNK).min(image.len())],
                },
                Request::TableCommit,
            ],
            ErrorCode::Sequence,
        )
        .await?;
    let (now, _, v) = active(s).await?;
    s.record(
        &TABLE_CUT,
        began && sent && rest_refused && now == Some(current),
        format!("{b}; {c}; then a new host: {}; {r}; {v}", hello.reply),
    );
    Ok(())
}
