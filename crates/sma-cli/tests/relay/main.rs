//! A hostile line between `sma flash` and `sma virtual-daq`: a relay in the
//! middle of two pseudo-terminals that flips bits, rewrites chunks (with a
//! recomputed frame CRC, or with the image's own CRC fixed up too), drops
//! chunks, cuts the line and loses the commit reply.
//!
//! Every scenario first flashes a good table A directly, then sends table B
//! through the relay, then asks the device directly (a `TableVerify` of its
//! own, not the host's word) which table is active: A, or B when the
//! transfer legitimately completed, never a damaged or tampered one. A
//! standalone run with the active table still reaches its goal.
//!
//! Each scenario runs against `sma virtual-daq` and against the serial
//! firmware in QEMU (`SMA_FIRMWARE` names its ELF directory, as for
//! `tests/firmware.rs`). Those need the firmware build, `qemu-system-arm` and
//! `socat`, so they are `#[ignore]`d; `scripts/test.sh` runs them.

mod processes;
#[path = "../common/qemu.rs"]
#[allow(dead_code, reason = "the relay runs on mps2-an386 only")]
mod qemu;
mod relay;
mod rig;
mod scenarios;
mod tables;

use processes::*;
use scenarios::*;

// ------------------------------------------------------------- the tests

/// Each scenario as a test on `sma virtual-daq` and one on the firmware in
/// QEMU (`#[ignore]`d: it needs the firmware build and qemu-system-arm;
/// `scripts/test.sh` runs the ignored tests).
macro_rules! on_every_device {
    ($($name:ident),* $(,)?) => {
        mod virtual_daq {
            $(#[test]
            fn $name() {
                super::$name(&super::Kind::Virtual);
            })*
        }
        mod qemu_firmware {
            $(#[test]
            #[ignore = "needs the firmware build and qemu-system-arm (scripts/test.sh runs it)"]
            fn $name() {
                super::$name(&super::Kind::Firmware(super::firmware()));
            })*
        }
    };
}

on_every_device!(
    bit_flips_in_chunks_are_caught_by_the_frame_crc,
    a_bit_flip_in_table_begin_is_caught,
    a_bit_flip_in_table_commit_is_caught,
    bit_flips_in_chunk_replies_make_the_host_send_the_chunk_again,
    a_rewritten_chunk_with_a_recomputed_frame_crc_is_refused_at_commit,
    a_tampered_image_with_a_fixed_up_inner_crc_never_becomes_active,
    a_dropped_chunk_is_sent_again_or_the_transfer_fails,
    a_chunk_that_never_arrives_leaves_the_old_table,
    a_swallowed_chunk_with_a_forged_ack_leaves_the_old_table,
    a_line_cut_mid_transfer_leaves_the_old_table,
    a_line_cut_before_the_commit_leaves_the_old_table,
    a_lost_commit_reply_is_resolved_by_table_verify,
);
