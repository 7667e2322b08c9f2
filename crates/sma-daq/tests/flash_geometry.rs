//! The policy store on the flash geometries of real parts (write units of
//! 1 to 32 bytes, erase units of 2 KiB pages to 128 KiB sectors), on a
//! flash that refuses a unit programmed twice and loses power after any
//! byte: each marker unit is written once per transfer, and a power cut
//! anywhere in a transfer leaves the old table or the new one active, never
//! none (if there was one) and never a mix; over transfers with cuts, the
//! newest committed table wins.

mod support;

use embedded_storage::nor_flash::NorFlash;
use proptest::prelude::*;
use sma_daq::protocol::ErrorCode;
use sma_daq::store::{
    BEGUN, GeometryError, MARKER_UNITS, MappedFlash, PolicyStore, marker_area, marker_unit,
};
use support::flash::{EraseCut, Op, Refusal, TestFlash, WriteCut};
use support::random_image;

use support::transfer::{Store, active, reboot, send, send_chunks, slot_size};

/// After a transfer of `new` over `old` (cut or not), what `now` is active
/// must be `old` (none only if there was none) or `new` with the next
/// generation, byte for byte. Whether `new` won.
fn old_or_new(
    old: &Option<(Vec<u8>, u32)>,
    new: &[u8],
    now: &Option<(Vec<u8>, u32)>,
) -> Result<bool, TestCaseError> {
    let next = old.as_ref().map_or(0, |(_, g)| *g) + 1;
    match now {
        None => {
            prop_assert!(old.is_none(), "the old table was lost");
            Ok(false)
        }
        Some((bytes, g)) if bytes[..] == new[..] => {
            prop_assert_eq!(*g, next, "the new table's generation");
            Ok(true)
        }
        Some(now) => {
            prop_assert!(
                old.as_ref() == Some(now),
                "active: {} bytes, generation {}, neither the old table nor the new",
                now.0.len(),
                now.1
            );
            Ok(false)
        }
    }
}

/// Which operation of a transfer a cut falls in.
#[derive(Debug, Clone, Copy)]
enum Pick {
    /// Counted from the first (the erase is 0, `BEGUN` 1).
    First(usize),
    /// Counted from the last (the first unit is 0, `!g` 1, `g` 2, the
    /// padded last unit or a chunk 3).
    Last(usize),
}

/// Plans a cut inside operation `op` (of those an uncut transfer does),
/// `per_mille` of the way through it: the budget in bytes.
fn budget(ops: &[Op], op: Pick, per_mille: u64) -> u64 {
    let i = match op {
        Pick::First(n) => n % ops.len(),
        Pick::Last(n) => ops.len() - 1 - n % ops.len(),
    };
    let before: u64 = ops[..i].iter().map(Op::cost).sum();
    before + ops[i].cost() * per_mille / 1000
}

/// A transfer of `new` with a power cut planned by `cut` (operation,
/// per mille, write model, erase model, seed), then a reset. Returns the
/// store after the reset and whether the transfer's commit reported
/// success.
fn transfer_with_cut<const W: usize, const E: usize>(
    s: Store<W, E>,
    new: &[u8],
    chunks: &[usize],
    cut: &Cut,
) -> Result<(Store<W, E>, bool), TestCaseError> {
    let slot = s.slot_size();
    let mut flash = s.into_flash();
    flash.take_log();
    // The operations of the transfer, uncut.
    let mut dry = PolicyStore::open(flash.clone(), slot).expect("geometry");
    prop_assert!(send(&mut dry, new, chunks).is_ok(), "uncut, it commits");
    let ops = dry.into_flash().take_log();
    let budget = budget(&ops, cut.op, cut.per_mille);
    flash.cut_after(budget, cut.write, cut.erase, cut.seed);
    let mut s = PolicyStore::open(flash, slot).expect("geometry");
    let committed = send(&mut s, new, chunks).is_ok();
    let off = s.flash().is_off();
    prop_assert_eq!(s.flash().violations(), &[] as &[Refusal]);
    prop_assert!(off || committed, "no cut and no commit");
    Ok((reboot(s), committed))
}

#[derive(Debug, Clone)]
struct Cut {
    op: Pick,
    per_mille: u64,
    write: WriteCut,
    erase: EraseCut,
    seed: u64,
}

fn cut() -> impl Strategy<Value = Cut> {
    (
        // Any operation, but the few around the commit and the erase as
        // often as all the chunks.
        prop_oneof![
            2 => any::<usize>().prop_map(Pick::First),
            1 => (0usize..2).prop_map(Pick::First),
            1 => (0usize..4).prop_map(Pick::Last),
        ],
        0u64..1000,
        prop_oneof![Just(WriteCut::Clean), Just(WriteCut::Indeterminate)],
        prop_oneof![
            Just(EraseCut::Ordered),
            Just(EraseCut::Scattered),
            Just(EraseCut::Descending)
        ],
        any::<u64>(),
    )
        .prop_map(|(op, per_mille, write, erase, seed)| Cut {
            op,
            per_mille,
            write,
            erase,
            seed,
        })
}

/// What the flash holds before the transfer that is cut.
#[derive(Debug, Clone, Copy)]
enum Start {
    /// Nothing.
    Empty,
    /// This many committed transfers (so from 2 on, the slot the next
    /// transfer erases holds an older committed table).
    Committed(u8),
    /// An image a probe put in slot A (0) or B (1), no markers.
    Probe(u8),
    /// A transfer that sent every chunk but never committed (the host went
    /// away), on an empty flash: no table, and the next transfer erases the
    /// abandoned slot.
    Abandoned,
}

fn start() -> impl Strategy<Value = Start> {
    prop_oneof![
        Just(Start::Empty),
        (1u8..=3).prop_map(Start::Committed),
        (0u8..=1).prop_map(Start::Probe),
        Just(Start::Abandoned),
    ]
}

fn chunks() -> impl Strategy<Value = Vec<usize>> {
    prop::collection::vec(1usize..=128, 1..6)
}

/// The store over a fresh flash brought to `start`, and its active table.
fn prepare<const W: usize, const E: usize>(
    extra: usize,
    start: Start,
    seed: u64,
) -> (Store<W, E>, Option<(Vec<u8>, u32)>) {
    let slot = slot_size::<W, E>(extra);
    let mut flash = TestFlash::<W, E>::new(2 * slot as usize);
    if let Start::Probe(at) = start {
        flash.load(usize::from(at) * slot as usize, &random_image(seed));
    }
    let mut s = PolicyStore::open(flash, slot).expect("geometry");
    if let Start::Committed(n) = start {
        for k in 0..u64::from(n) {
            send(&mut s, &random_image(seed.wrapping_add(k)), &[128]).expect("clean transfer");
        }
    }
    if let Start::Abandoned = start {
        send_chunks(&mut s, &random_image(seed), &[128]).expect("chunks");
        s = reboot(s);
    }
    let old = active(&s);
    match start {
        Start::Empty | Start::Abandoned => assert!(old.is_none()),
        Start::Committed(n) => assert_eq!(old.as_ref().map(|o| o.1), Some(u32::from(n))),
        Start::Probe(at) => {
            assert_eq!(old.as_ref().map(|o| o.1), Some(0));
            assert_eq!(s.info().map(|i| i.slot), Some(at));
        }
    }
    (s, old)
}

#[derive(Debug, Clone)]
struct OneCut {
    extra: usize,
    start: Start,
    seed: u64,
    chunks: Vec<usize>,
    cut: Cut,
}

fn one_cut<const W: usize, const E: usize>(c: &OneCut) -> Result<(), TestCaseError> {
    let (s, old) = prepare::<W, E>(c.extra, c.start, c.seed);
    let new = random_image(c.seed.wrapping_add(100));
    let (mut s, committed) = transfer_with_cut(s, &new, &c.chunks, &c.cut)?;
    let now = active(&s);
    let won = old_or_new(&old, &new, &now)?;
    prop_assert!(won || !committed, "a commit that succeeded was lost");
    // The store recovers from whatever the cut left: the next transfer
    // (erasing a slot the cut may have left half erased) wins.
    let third = random_image(c.seed.wrapping_add(200));
    let info = send(&mut s, &third, &c.chunks);
    prop_assert_eq!(s.flash().violations(), &[] as &[Refusal]);
    let info = info.map_err(|e| TestCaseError::fail(format!("after the cut: {e:?}")))?;
    prop_assert_eq!(info.generation, now.as_ref().map_or(0, |n| n.1) + 1);
    let s = reboot(s);
    prop_assert_eq!(active(&s).map(|a| a.0), Some(third));
    Ok(())
}

#[derive(Debug, Clone)]
struct Sequence {
    extra: usize,
    probe: Option<u8>,
    seed: u64,
    /// Per transfer: chunk sizes, and how it ends.
    steps: Vec<(Vec<usize>, Ending)>,
}

/// How a transfer in a sequence ends.
#[derive(Debug, Clone)]
enum Ending {
    /// Committed.
    Commit,
    /// Every chunk sent, no commit (the host went away), then a reset.
    Abandon,
    /// A power cut.
    Cut(Cut),
}

fn ending() -> impl Strategy<Value = Ending> {
    prop_oneof![
        2 => Just(Ending::Commit),
        1 => Just(Ending::Abandon),
        5 => cut().prop_map(Ending::Cut),
    ]
}

fn sequence<const W: usize, const E: usize>(c: &Sequence) -> Result<(), TestCaseError> {
    let start = c.probe.map_or(Start::Empty, Start::Probe);
    let (mut s, mut current) = prepare::<W, E>(c.extra, start, c.seed);
    for (k, (chunks, ending)) in c.steps.iter().enumerate() {
        let new = random_image(c.seed.wrapping_add(1000 + k as u64));
        let committed = match ending {
            Ending::Cut(cut) => {
                let (after, committed) = transfer_with_cut(s, &new, chunks, cut)?;
                s = after;
                committed
            }
            Ending::Commit => {
                let r = send(&mut s, &new, chunks);
                prop_assert_eq!(s.flash().violations(), &[] as &[Refusal]);
                prop_assert!(r.is_ok(), "uncut transfer {}: {:?}", k, r);
                s = reboot(s);
                true
            }
            Ending::Abandon => {
                let r = send_chunks(&mut s, &new, chunks);
                prop_assert!(r.is_ok(), "transfer {}: {:?}", k, r);
                s = reboot(s);
                false
            }
        };
        let now = active(&s);
        let won = old_or_new(&current, &new, &now)?;
        prop_assert!(won || !committed, "transfer {}: its commit was lost", k);
        current = now;
    }
    Ok(())
}

/// Runs `$f::<W, E>($case)` for the geometry `($w, $e)`.
macro_rules! on_geometry {
    ($f:ident, $w:expr, $e:expr, $case:expr) => {
        match ($w, $e) {
            (1, 2048) => $f::<1, 2048>($case),
            (1, 16384) => $f::<1, 16384>($case),
            (1, 131072) => $f::<1, 131072>($case),
            (4, 2048) => $f::<4, 2048>($case),
            (4, 16384) => $f::<4, 16384>($case),
            (4, 131072) => $f::<4, 131072>($case),
            (8, 2048) => $f::<8, 2048>($case),
            (8, 16384) => $f::<8, 16384>($case),
            (8, 131072) => $f::<8, 131072>($case),
            (16, 2048) => $f::<16, 2048>($case),
            (16, 16384) => $f::<16, 16384>($case),
            (16, 131072) => $f::<16, 131072>($case),
            (32, 2048) => $f::<32, 2048>($case),
            (32, 16384) => $f::<32, 16384>($case),
            (32, 131072) => $f::<32, 131072>($case),
            other => panic!("no geometry {other:?}"),
        }
    };
}

/// Write sizes and erase sizes of real parts: 4-byte words, the double
/// word of STM32L4/G4/WB, the 16- and 32-byte flash words of STM32U5/H7;
/// 2 KiB pages to 128 KiB sectors. 2 KiB-page slots span 2 or 3 pages.
fn geometry() -> impl Strategy<Value = (usize, usize, usize)> {
    (
        prop::sample::select(vec![1usize, 4, 8, 16, 32]),
        prop::sample::select(vec![2048usize, 16384, 131072]),
        0usize..=1,
    )
        .prop_map(|(w, e, extra)| (w, e, if e == 2048 { extra } else { 0 }))
}

/// Cases of each property (fixed, so the report can name the count).
const ONE_CUT_CASES: u32 = 1000;
const SEQUENCE_CASES: u32 = 300;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(ONE_CUT_CASES))]

    /// A power cut at any byte of a transfer (the erase, `BEGUN`, any
    /// chunk, the padded last unit, `g`, `!g`, the first unit) of a random
    /// image in random chunks leaves the old table or the new one active.
    #[test]
    fn a_power_cut_leaves_the_old_table_or_the_new(
        (w, e, extra) in geometry(),
        start in start(),
        seed in any::<u64>(),
        chunks in chunks(),
        cut in cut(),
    ) {
        let case = OneCut { extra, start, seed, chunks, cut };
        on_geometry!(one_cut, w, e, &case)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(SEQUENCE_CASES))]

    /// Transfers one after another, some cut: each time the table active
    /// after the reset is the one before or the new one, a committed
    /// transfer always wins, and generations count the tables that won.
    #[test]
    fn over_cut_transfers_the_newest_committed_wins(
        (w, e, extra) in geometry(),
        probe in prop::option::of(0u8..=1),
        seed in any::<u64>(),
        steps in prop::collection::vec(
            (chunks(), ending()),
            2..7,
        ),
    ) {
        let case = Sequence { extra, probe, seed, steps };
        on_geometry!(sequence, w, e, &case)?;
    }
}

/// Every marker unit is programmed exactly once per transfer (`BEGUN`,
/// `g`, `!g`; the reserved one never), holds its value in its first four
/// bytes and `0xFF` after, and every unit of the image once.
fn markers_once<const W: usize, const E: usize>() {
    let slot = slot_size::<W, E>(0);
    let unit = marker_unit(W);
    let mut s: Store<W, E> =
        PolicyStore::open(TestFlash::new(2 * slot as usize), slot).expect("geometry");
    for k in 0..4u64 {
        let img = random_image(k);
        let mut flash = s.into_flash();
        flash.reset_counts();
        s = PolicyStore::open(flash, slot).expect("geometry");
        let info = send(&mut s, &img, &[13, 128, 5]).expect("transfer");
        assert_eq!(u64::from(info.generation), k + 1);
        let f = s.flash();
        assert_eq!(f.violations(), &[] as &[Refusal], "W {W}");
        assert_eq!(f.max_writes(), 1, "W {W}: a unit programmed twice");
        let start = usize::from(info.slot) * slot as usize;
        let markers = start + slot as usize - MARKER_UNITS * unit;
        let g = info.generation;
        for (i, value) in [Some(BEGUN), None, Some(g), Some(!g)]
            .into_iter()
            .enumerate()
        {
            let at = markers + i * unit;
            for o in (at..at + unit).step_by(W) {
                assert_eq!(
                    f.writes_at(o),
                    u32::from(value.is_some()),
                    "W {W}, marker {i}, byte {}",
                    o - at
                );
            }
            let bytes = &f.mapped()[at..at + unit];
            let expect = value.unwrap_or(u32::MAX).to_le_bytes();
            assert_eq!(&bytes[..4], &expect, "W {W}, marker {i}");
            assert!(bytes[4..].iter().all(|&b| b == 0xff), "W {W}, marker {i}");
        }
        for o in (start..start + img.len()).step_by(W) {
            assert_eq!(f.writes_at(o), 1, "W {W}: image unit at {}", o - start);
        }
        // Padding: the rest of the last unit is 0xFF.
        let end = start + img.len().next_multiple_of(W);
        assert!(
            f.mapped()[start + img.len()..end]
                .iter()
                .all(|&b| b == 0xff)
        );
        assert_eq!(&f.mapped()[start..start + img.len()], &img[..]);
    }
}

#[test]
fn each_marker_unit_is_written_once_per_transfer() {
    markers_once::<1, 2048>();
    markers_once::<2, 2048>();
    markers_once::<4, 2048>();
    markers_once::<8, 2048>();
    markers_once::<16, 16384>();
    markers_once::<32, 2048>();
    markers_once::<32, 131072>();
}

/// Many transfers in chunks of awkward sizes on each geometry, with a reset
/// after each: slots alternate, generations count, nothing is written twice.
fn alternate<const W: usize, const E: usize>(extra: usize) {
    let slot = slot_size::<W, E>(extra);
    let mut s: Store<W, E> =
        PolicyStore::open(TestFlash::new(2 * slot as usize), slot).expect("geometry");
    assert_eq!(s.capacity(), slot - marker_area(W) as u32);
    for (k, chunks) in [[1, 1], [3, 7], [31, 33], [128, 128], [5, 128]]
        .iter()
        .enumerate()
    {
        let img = random_image(k as u64);
        let info = send(&mut s, &img, chunks).expect("transfer");
        assert_eq!((info.slot, info.generation), ((k % 2) as u8, k as u32 + 1));
        assert_eq!(s.flash().violations(), &[] as &[Refusal], "W {W} E {E}");
        s = reboot(s);
        assert_eq!(active(&s), Some((img, k as u32 + 1)), "W {W} E {E}");
    }
}

#[test]
fn transfers_alternate_on_every_geometry() {
    alternate::<1, 2048>(1);
    alternate::<4, 2048>(0);
    alternate::<8, 2048>(1);
    alternate::<8, 4096>(0);
    alternate::<16, 16384>(0);
    alternate::<32, 2048>(1);
    alternate::<32, 131072>(0);
}

#[test]
fn open_checks_the_geometry() {
    type Big = TestFlash<8, 131072>;
    let open = |len: usize, slot: u32| PolicyStore::open(Big::new(len), slot).map(|_| ());
    assert_eq!(open(2 * 131072, 131072), Ok(()));
    // A slot must be whole sectors: a 16 KiB slot on 128 KiB sectors would
    // erase its neighbour.
    assert_eq!(
        open(2 * 131072, 16384),
        Err(GeometryError::SlotSize {
            slot_size: 16384,
            erase_size: 131072,
            write_size: 8
        })
    );
    assert!(matches!(
        open(131072, 131072),
        Err(GeometryError::Capacity {
            need: Some(262144),
            ..
        })
    ));
    // A slot that holds the markers but not the smallest image.
    let tiny = |slot: u32| {
        PolicyStore::open(TestFlash::<32, 64>::new(2 * slot as usize), slot).map(|_| ())
    };
    assert_eq!(
        tiny(192),
        Err(GeometryError::SlotTooSmall {
            slot_size: 192,
            need: 4 * 32 + 96
        })
    );
    assert_eq!(tiny(256), Ok(()));
    // Images up to the marker area, no more.
    let mut s = PolicyStore::open(Big::new(2 * 131072), 131072).expect("geometry");
    assert_eq!(s.capacity(), 131072 - 32);
    assert_eq!(s.begin(131072 - 31, 0), Err(ErrorCode::BadValue));
    assert_eq!(s.begin(131072 - 32, 0), Ok(()));
}

#[test]
fn the_test_flash_is_strict() {
    let mut f = TestFlash::<8, 2048>::new(4096);
    f.write(0, &[0xf0; 8]).expect("write");
    // Only clearing bits, but a second program of the unit.
    assert_eq!(f.write(0, &[0x00; 8]), Err(Refusal::Twice { unit: 0 }));
    assert_eq!(f.write(4, &[0; 8]), Err(Refusal::NotAligned));
    assert_eq!(f.write(8, &[0; 4]), Err(Refusal::NotAligned));
    assert_eq!(f.erase(0, 1024), Err(Refusal::NotAligned));
    assert_eq!(f.write(4096, &[0; 8]), Err(Refusal::OutOfBounds));
    assert_eq!(f.violations().len(), 5);
    f.erase(0, 2048).expect("erase");
    f.write(0, &[0x00; 8]).expect("after the erase");

    // A write cut after 12 bytes: 12 landed, the second unit is programmed
    // (and may not be programmed again), the third untouched; the power is
    // off until it comes back.
    f.erase(0, 4096).expect("erase");
    f.cut_after(12, WriteCut::Clean, EraseCut::Ordered, 1);
    assert_eq!(f.write(0, &[0; 24]), Err(Refusal::PowerCut));
    assert!(f.is_off());
    assert_eq!(&f.mapped()[..24], &[[0; 12], [0xff; 12]].concat()[..]);
    assert_eq!(f.erase(0, 2048), Err(Refusal::PowerCut));
    f.power_on();
    assert_eq!(f.write(8, &[0; 8]), Err(Refusal::Twice { unit: 8 }));
    f.write(16, &[0; 8]).expect("untouched unit");

    // An indeterminate cut: the cut unit holds bits between old and new.
    f.erase(0, 4096).expect("erase");
    f.cut_after(3, WriteCut::Indeterminate, EraseCut::Ordered, 7);
    assert_eq!(f.write(0, &[0x00; 8]), Err(Refusal::PowerCut));
    assert_ne!(&f.mapped()[..8], &[0xff; 8], "some bits cleared");
    assert_ne!(&f.mapped()[..8], &[0x00; 8], "not all");
    f.power_on();

    // An erase cut 3 KiB into 4 KiB: the first sector erased, the second
    // half erased (ordered: its first half) and not writable until erased.
    f.erase(0, 4096).expect("erase");
    f.write(2048, &[0; 8]).expect("write");
    f.write(4088, &[0; 8]).expect("write");
    f.cut_after(3072, WriteCut::Clean, EraseCut::Ordered, 1);
    assert_eq!(f.erase(0, 4096), Err(Refusal::PowerCut));
    f.power_on();
    assert_eq!(&f.mapped()[2048..2056], &[0xff; 8]);
    assert_eq!(&f.mapped()[4088..4096], &[0; 8]);
    assert!(matches!(f.write(2056, &[0; 8]), Err(Refusal::Twice { .. })));
    f.write(0, &[0; 8]).expect("the whole sector was erased");

    // Scattered: some bytes of the cut sector erased, some old.
    let mut f = TestFlash::<8, 2048>::new(2048);
    for o in (0..2048).step_by(8) {
        f.write(o, &[0; 8]).expect("write");
    }
    f.cut_after(1024, WriteCut::Clean, EraseCut::Scattered, 3);
    assert_eq!(f.erase(0, 2048), Err(Refusal::PowerCut));
    let erased = f.mapped().iter().filter(|&&b| b == 0xff).count();
    assert!((256..1792).contains(&erased), "{erased} erased");
    let log = f.take_log();
    assert_eq!(log.last(), Some(&Op::Erase { from: 0, to: 2048 }));
}
