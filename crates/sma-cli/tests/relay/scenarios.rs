//! The scenarios: one attack on the line each, and what the device must
//! end up with.

use super::processes::*;
use super::relay::*;
use super::rig::*;
use super::tables::*;

use sma_daq::protocol::{ErrorCode, Frame, Request, Response};
use sma_policy::image::{self, Image};

/// Flips one random bit in a quarter of the host's `TableChunk` frames
/// (first sendings and retries alike).
pub(crate) struct FlipChunks {
    pub(crate) rng: Rng,
}

impl Attack for FlipChunks {
    fn on_host(&mut self, raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        match frame.map(|f| &f.body) {
            Some(Request::TableChunk { .. }) if self.rng.next().is_multiple_of(4) => {
                Act::Send(flip_bit(raw, &mut self.rng))
            }
            _ => Act::Forward,
        }
    }
}

pub(crate) fn bit_flips_in_chunks_are_caught_by_the_frame_crc(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(FlipChunks {
        rng: Rng(0x5eed_1234_abcd_0001),
    });
    let flipped = log.count("TableChunk", "rewritten");
    assert!(flipped > 0, "the relay flipped no chunk: {:?}", log.host);
    assert!(
        log.bad_frames() >= flipped,
        "{flipped} flipped frames but {} BadFrame refusals",
        log.bad_frames()
    );
    rig.expect_outcome(&out, &log, "after bit flips in chunks");
}

/// Flips one bit of the first frame of `kind` only.
pub(crate) struct FlipFirst {
    pub(crate) kind: &'static str,
    pub(crate) done: bool,
    pub(crate) rng: Rng,
}

impl Attack for FlipFirst {
    fn on_host(&mut self, raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        if !self.done && frame.is_some_and(|f| kind(&f.body) == self.kind) {
            self.done = true;
            return Act::Send(flip_bit(raw, &mut self.rng));
        }
        Act::Forward
    }
}

/// One bit flipped in the first frame of `kind`: a `BadFrame`, and the
/// outcome of an untampered transfer or the old table.
fn a_bit_flip_in_the_first_is_caught(device: &Kind, kind: &'static str, seed: u64) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(FlipFirst {
        kind,
        done: false,
        rng: Rng(seed),
    });
    assert_eq!(log.count(kind, "rewritten"), 1, "{:?}", log.host);
    assert!(log.bad_frames() >= 1, "no BadFrame: {:?}", log.device);
    rig.expect_outcome(&out, &log, &format!("after a bit flip in {kind}"));
}

pub(crate) fn a_bit_flip_in_table_begin_is_caught(device: &Kind) {
    a_bit_flip_in_the_first_is_caught(device, "TableBegin", 0x0bad_cafe_0000_0007);
}

pub(crate) fn a_bit_flip_in_table_commit_is_caught(device: &Kind) {
    a_bit_flip_in_the_first_is_caught(device, "TableCommit", 0x0bad_cafe_0000_0009);
}

/// Flips one random bit in a quarter of the device's replies to `TableChunk`:
/// the host sends the chunk again, and the device acknowledges a repeated
/// last chunk without writing it twice.
pub(crate) struct FlipChunkReplies {
    pub(crate) rng: Rng,
    pub(crate) chunk_seqs: Vec<u16>,
}

impl Attack for FlipChunkReplies {
    fn on_host(&mut self, _raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        if let Some(Frame {
            seq,
            body: Request::TableChunk { .. },
        }) = frame
        {
            self.chunk_seqs.push(*seq);
        }
        Act::Forward
    }

    fn on_device(&mut self, raw: &[u8], frame: Option<&Frame<Response>>) -> Act {
        match frame {
            Some(f) if self.chunk_seqs.contains(&f.seq) && self.rng.next().is_multiple_of(4) => {
                Act::Send(flip_bit(raw, &mut self.rng))
            }
            _ => Act::Forward,
        }
    }
}

pub(crate) fn bit_flips_in_chunk_replies_make_the_host_send_the_chunk_again(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(FlipChunkReplies {
        rng: Rng(0x0dd_f00d_0000_0003),
        chunk_seqs: Vec::new(),
    });
    let flipped = log
        .device
        .iter()
        .filter(|(_, act)| *act == "rewritten")
        .count();
    assert!(flipped > 0, "the relay flipped no reply: {:?}", log.device);
    rig.expect_outcome(&out, &log, "after bit flips in the chunks' replies");
    if out.status.success() {
        let chunks = log.count("TableChunk", "forwarded");
        let needed = rig.b.bytes.len().div_ceil(128);
        assert!(
            chunks > needed,
            "{chunks} chunk frames for {needed} chunks and {flipped} damaged replies: none sent again"
        );
    }
}

/// Rewrites one byte of the chunk at `offset` and re-encodes the frame, so
/// that its frame CRC is right again.
pub(crate) struct RewriteChunk {
    pub(crate) offset: u32,
}

impl Attack for RewriteChunk {
    fn on_host(&mut self, _raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        match frame {
            Some(Frame {
                seq,
                body: Request::TableChunk { offset, data },
            }) if *offset == self.offset => {
                let mut data = data.to_vec();
                data[10] ^= 0x55;
                Act::Send(wire(
                    *seq,
                    Request::TableChunk {
                        offset: *offset,
                        data: &data,
                    },
                ))
            }
            _ => Act::Forward,
        }
    }
}

pub(crate) fn a_rewritten_chunk_with_a_recomputed_frame_crc_is_refused_at_commit(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(RewriteChunk { offset: 5 * 128 });
    let (_, stderr) = text(&out);
    assert!(
        log.count("TableChunk", "rewritten") >= 1,
        "the relay rewrote no chunk: {:?}",
        log.host
    );
    assert_eq!(
        log.replies_to("TableCommit"),
        [&Response::Error(ErrorCode::BadTable)],
        "the device's answer to the commit"
    );
    rig.expect_failed(&out, "after a rewritten chunk");
    assert!(stderr.contains("BadTable"), "{stderr}");
    rig.expect_active(&rig.a, "after a rewritten chunk");
}

/// Sends a tampered image: one table entry changed (still a valid table)
/// and the image's trailing CRC fixed up, every frame CRC recomputed.
pub(crate) struct Tampered {
    pub(crate) image: Vec<u8>,
}

impl Tampered {
    /// Table B with one state cell pointed at another of its rows (another
    /// valid row of actions), and its own CRC patched.
    pub(crate) fn of(b: &[u8]) -> Self {
        let img = Image::parse(b).expect("valid");
        let [ns, nt, _, _] = img.counts();
        let rows = img.shape().rows as u16;
        assert!(rows > 1, "the table has more than one row");
        let histories = if img.directional() { 4 } else { 1 };
        let entry = img.row_index_offset() + 2 * (((ns / 2) * nt + nt / 2) * histories);
        let mut image = b.to_vec();
        let r = u16::from_le_bytes([image[entry], image[entry + 1]]);
        let changed = (r + 1) % rows;
        image[entry..entry + 2].copy_from_slice(&changed.to_le_bytes());
        let n = image.len();
        let crc = image::crc32(&image[..n - 4]);
        image[n - 4..].copy_from_slice(&crc.to_le_bytes());
        Image::parse(&image).expect("the tampered image is a valid table");
        assert_ne!(crc_of(&image), crc_of(b));
        Self { image }
    }
}

impl Attack for Tampered {
    fn on_host(&mut self, _raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        match frame {
            Some(Frame {
                seq,
                body: Request::TableChunk { offset, data },
            }) => {
                let start = *offset as usize;
                let Some(ours) = self.image.get(start..start + data.len()) else {
                    return Act::Forward;
                };
                if ours == *data {
                    return Act::Forward;
                }
                Act::Send(wire(
                    *seq,
                    Request::TableChunk {
                        offset: *offset,
                        data: ours,
                    },
                ))
            }
            _ => Act::Forward,
        }
    }
}

/// Fails on today's main: `TableBegin.crc32` is the CRC-32 of the whole
/// image, its own CRC included, which is the same constant residue for
/// every intact image; so a tampered image with a fixed-up inner CRC passes
/// the commit. It passes once `TableBegin` announces the CRC of the image
/// without its trailing CRC.
pub(crate) fn a_tampered_image_with_a_fixed_up_inner_crc_never_becomes_active(device: &Kind) {
    let rig = Rig::new(device);
    let tampered = Tampered::of(&rig.b.bytes);
    let tampered_crc = crc_of(&tampered.image);
    let (out, log) = rig.flash_b_through(tampered);
    let (stdout, stderr) = text(&out);
    assert!(
        log.count("TableChunk", "rewritten") >= 2,
        "the relay rewrote the changed chunk and the last one: {:?}",
        log.host
    );
    let active = active_table(rig.dev.port());
    assert!(
        active.is_some_and(|i| i.crc32 != tampered_crc),
        "the tampered image (CRC-32 {tampered_crc:#010x}) became active: {}; flash said: {stdout}{stderr}",
        describe(active.as_ref())
    );
    assert_eq!(
        log.replies_to("TableCommit"),
        [&Response::Error(ErrorCode::BadTable)],
        "the device's answer to the commit of a tampered image"
    );
    rig.expect_failed(&out, "after a tampered image");
    rig.expect_active(&rig.a, "after a tampered image");
}

/// Swallows the chunk at `offset`: its first `times` sendings; with
/// `forge_ack`, it answers the host with an `Ack` of its own instead.
pub(crate) struct DropChunk {
    pub(crate) offset: u32,
    pub(crate) times: usize,
    pub(crate) forge_ack: bool,
}

impl Attack for DropChunk {
    fn on_host(&mut self, _raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        match frame {
            Some(Frame {
                seq,
                body: Request::TableChunk { offset, .. },
            }) if *offset == self.offset && self.times > 0 => {
                self.times -= 1;
                if self.forge_ack {
                    Act::Answer(wire(*seq, Response::Ack))
                } else {
                    Act::Drop
                }
            }
            _ => Act::Forward,
        }
    }
}

pub(crate) fn a_dropped_chunk_is_sent_again_or_the_transfer_fails(device: &Kind) {
    let rig = Rig::new(device);
    let offset = 7 * 128;
    let (out, log) = rig.flash_b_through(DropChunk {
        offset,
        times: 1,
        forge_ack: false,
    });
    assert_eq!(log.count("TableChunk", "dropped"), 1, "{:?}", log.host);
    rig.expect_outcome(&out, &log, "after one dropped chunk");
    if out.status.success() {
        let sent = log.host.iter().filter(|f| f.offset == Some(offset)).count();
        assert!(sent >= 2, "B became active without chunk {offset} resent");
    }
}

pub(crate) fn a_chunk_that_never_arrives_leaves_the_old_table(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(DropChunk {
        offset: 7 * 128,
        times: usize::MAX,
        forge_ack: false,
    });
    assert!(log.count("TableChunk", "dropped") >= 1, "{:?}", log.host);
    rig.expect_failed(&out, "after a chunk that never arrived");
    rig.expect_active(&rig.a, "after a chunk that never arrived");
}

pub(crate) fn a_swallowed_chunk_with_a_forged_ack_leaves_the_old_table(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(DropChunk {
        offset: 7 * 128,
        times: 1,
        forge_ack: true,
    });
    assert_eq!(log.count("TableChunk", "answered"), 1, "{:?}", log.host);
    assert!(
        log.replies_to("TableChunk")
            .contains(&&Response::Error(ErrorCode::Sequence)),
        "the device refuses the chunk after the gap: {:?}",
        log.device
    );
    rig.expect_outcome(&out, &log, "after a swallowed chunk and a forged Ack");
}

/// Cuts the line at the first frame for which `at` says so.
pub(crate) struct CutAt<F: FnMut(&Request<'_>) -> bool + Send + 'static> {
    pub(crate) at: F,
}

impl<F: FnMut(&Request<'_>) -> bool + Send + 'static> Attack for CutAt<F> {
    fn on_host(&mut self, _raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        match frame {
            Some(f) if (self.at)(&f.body) => Act::Cut,
            _ => Act::Forward,
        }
    }
}

pub(crate) fn a_line_cut_mid_transfer_leaves_the_old_table(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(CutAt {
        at: |r: &Request<'_>| matches!(r, Request::TableChunk { offset, .. } if *offset >= 20 * 128),
    });
    assert_eq!(log.count("TableChunk", "cut"), 1, "{:?}", log.host);
    rig.expect_failed(&out, "after a cut line");
    rig.expect_active(&rig.a, "after a cut line");
    // The device is not stuck in the half transfer: B goes there directly.
    ok(&rig.flash_directly(&rig.b));
    rig.expect_active(&rig.b, "after flashing B directly");
}

pub(crate) fn a_line_cut_before_the_commit_leaves_the_old_table(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(CutAt {
        at: |r: &Request<'_>| matches!(r, Request::TableCommit),
    });
    assert_eq!(log.count("TableCommit", "cut"), 1, "{:?}", log.host);
    let chunks = log.count("TableChunk", "forwarded");
    assert!(
        chunks * 128 >= rig.b.bytes.len(),
        "every chunk went through first ({chunks})"
    );
    rig.expect_failed(&out, "after a line cut before the commit");
    rig.expect_active(&rig.a, "after a line cut before the commit");
}

/// Swallows the device's reply to the first `TableCommit`.
#[derive(Default)]
pub(crate) struct LoseCommitReply {
    pub(crate) commit_seq: Option<u16>,
    pub(crate) lost: bool,
}

impl Attack for LoseCommitReply {
    fn on_host(&mut self, _raw: &[u8], frame: Option<&Frame<Request<'_>>>) -> Act {
        if let Some(Frame {
            seq,
            body: Request::TableCommit,
        }) = frame
        {
            self.commit_seq.get_or_insert(*seq);
        }
        Act::Forward
    }

    fn on_device(&mut self, _raw: &[u8], frame: Option<&Frame<Response>>) -> Act {
        match (frame, self.commit_seq) {
            (Some(f), Some(seq)) if f.seq == seq && !self.lost => {
                self.lost = true;
                Act::Drop
            }
            _ => Act::Forward,
        }
    }
}

/// Fails on today's main: `sma flash` gives up when the commit reply is
/// lost although the new table is active. It passes once `flash` resolves
/// a lost commit reply with `TableVerify`.
pub(crate) fn a_lost_commit_reply_is_resolved_by_table_verify(device: &Kind) {
    let rig = Rig::new(device);
    let (out, log) = rig.flash_b_through(LoseCommitReply::default());
    let (stdout, stderr) = text(&out);
    let lost: Vec<_> = log.device.iter().filter(|(_, a)| *a == "dropped").collect();
    assert!(
        matches!(lost.as_slice(), [(Frame { body: Response::Table(t), .. }, _)] if t.crc32 == rig.b.crc32()),
        "the relay swallowed the commit's reply: {lost:?}; flash said: {stdout}{stderr}"
    );
    // The device committed B: it is active, whatever the host concluded.
    let active = active_table(rig.dev.port());
    assert!(
        active.is_some_and(|i| i.crc32 == rig.b.crc32()),
        "{}",
        describe(active.as_ref())
    );
    assert!(
        out.status.success(),
        "flash must find out with TableVerify that B is active: {}\n{stdout}{stderr}",
        out.status
    );
    assert!(
        stdout.contains(&format!("CRC-32 {:#010x}", rig.b.crc32())),
        "{stdout}"
    );
    rig.expect_active(&rig.b, "after a lost commit reply");
}
