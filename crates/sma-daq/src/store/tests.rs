//! The store's own tests: transfers, slots, geometry, RAM flash.

use super::*;
use embedded_storage::nor_flash::NorFlash;

fn image(seed: u64) -> Vec<u8> {
    let text = include_str!("../../../sma-policy/tests/data/tiny-policy.json");
    let mut p: sma_policy::Policy = serde_json::from_str(text).expect("policy");
    p.metadata.seed = seed;
    sma_policy::image::encode(&p).expect("encodes")
}

const SLOT: u32 = 16 * 1024;

fn store() -> PolicyStore<RamFlash<Vec<u8>>> {
    PolicyStore::open(RamFlash::erased(vec![0; 2 * SLOT as usize]), SLOT).expect("geometry")
}

fn send(s: &mut PolicyStore<RamFlash<Vec<u8>>>, img: &[u8]) -> Result<TableInfo, ErrorCode> {
    s.begin(img.len() as u32, crate::protocol::table_crc(img))?;
    for (i, c) in img.chunks(128).enumerate() {
        s.chunk((i * 128) as u32, c)?;
    }
    s.commit()
}

#[test]
fn transfers_alternate_slots_and_count_generations() {
    let mut s = store();
    assert!(s.info().is_none());
    let a = image(1);
    let info = send(&mut s, &a).expect("first table");
    assert_eq!((info.slot, info.generation), (0, 1));
    let info = send(&mut s, &image(2)).expect("second table");
    assert_eq!((info.slot, info.generation), (1, 2));
    assert_eq!(s.image().expect("active").seed(), 2);
    // Reopening (a reset) finds the same table.
    let s = PolicyStore::open(s.flash, SLOT).expect("geometry");
    assert_eq!(s.info().expect("active").generation, 2);
}

#[test]
fn a_bad_transfer_leaves_the_old_table_active() {
    let mut s = store();
    let old = send(&mut s, &image(1)).expect("first table");
    let new = image(2);
    let crc = crate::protocol::table_crc(&new);
    // A corrupted byte: the announced CRC does not match.
    let mut bad = new.clone();
    bad[300] ^= 1;
    s.begin(bad.len() as u32, crc).expect("begin");
    for (i, c) in bad.chunks(128).enumerate() {
        s.chunk((i * 128) as u32, c).expect("chunk");
    }
    assert_eq!(s.commit(), Err(ErrorCode::BadTable));
    assert_eq!(s.info(), Some(old));
    // Interrupted: begun, half sent, never committed; then a reset.
    s.begin(new.len() as u32, crc).expect("begin");
    s.chunk(0, &new[..128]).expect("chunk");
    let mut s = PolicyStore::open(s.flash, SLOT).expect("geometry");
    assert_eq!(s.info(), Some(old));
    // Every byte sent but no commit, then a reset: still the old one.
    s.begin(new.len() as u32, crc).expect("begin");
    for (i, c) in new.chunks(128).enumerate() {
        s.chunk((i * 128) as u32, c).expect("chunk");
    }
    let mut s = PolicyStore::open(s.flash, SLOT).expect("geometry");
    assert_eq!(s.info(), Some(old));
    // Out of order, and a commit without a transfer.
    s.begin(new.len() as u32, crc).expect("begin");
    assert_eq!(s.chunk(128, &new[128..256]), Err(ErrorCode::Sequence));
    s.chunk(0, &new[..128]).expect("chunk");
    s.chunk(0, &new[..128])
        .expect("a retried chunk is acknowledged");
    assert_eq!(s.chunk(0, &new[4..132]), Err(ErrorCode::Sequence));
    assert_eq!(s.commit(), Err(ErrorCode::BadTable), "incomplete");
    assert_eq!(s.commit(), Err(ErrorCode::Sequence));
    assert_eq!(s.info(), Some(old));
    // Too long for a slot.
    assert_eq!(s.begin(SLOT, 0), Err(ErrorCode::BadValue));
    assert_eq!(s.info(), Some(old));
}

#[test]
fn a_probe_programmed_image_is_found() {
    let img = image(7);
    let mut mem = vec![0u8; 2 * SLOT as usize]; // QEMU RAM starts zeroed
    mem[SLOT as usize..SLOT as usize + img.len()].copy_from_slice(&img);
    let mut s = PolicyStore::open(RamFlash::new(mem), SLOT).expect("geometry");
    let info = s.info().expect("image in slot B");
    assert_eq!((info.slot, info.generation), (1, 0));
    // The next transfer goes to A and wins.
    let info = send(&mut s, &image(8)).expect("transfer");
    assert_eq!((info.slot, info.generation), (0, 1));
}

#[test]
fn open_refuses_a_geometry_that_does_not_fit() {
    let open = |len: usize, slot: u32| {
        PolicyStore::open(RamFlash::erased(vec![0u8; len]), slot).map(|_| ())
    };
    assert_eq!(open(2 * SLOT as usize, SLOT), Ok(()));
    assert_eq!(open(3 * SLOT as usize, SLOT), Ok(()), "room to spare");
    // Not a multiple of the 4 KiB erase unit, or none at all.
    for slot in [0, 100, SLOT + 4, SLOT - 2048] {
        assert!(
            matches!(
                open(2 * SLOT as usize, slot),
                Err(GeometryError::SlotSize { .. })
            ),
            "{slot}"
        );
    }
    // Two slots past the flash, or past a 32-bit offset.
    assert_eq!(
        open(2 * SLOT as usize - 1, SLOT),
        Err(GeometryError::Capacity {
            need: Some(2 * SLOT),
            capacity: 2 * SLOT as usize - 1
        })
    );
    assert_eq!(
        open(8192, 0x8000_0000),
        Err(GeometryError::Capacity {
            need: None,
            capacity: 8192
        })
    );
    let e = open(8192, 0x8000_0000).expect_err("too big");
    assert!(e.to_string().contains("4 GiB"), "{e}");
}

#[test]
fn chunks_of_any_length_and_any_image_length() {
    let img = image(3);
    for size in [1, 3, 5, 7, 64, 127, 128] {
        let mut s = store();
        s.begin(img.len() as u32, crate::protocol::table_crc(&img))
            .expect("begin");
        for (i, c) in img.chunks(size).enumerate() {
            s.chunk((i * size) as u32, c).expect("chunk");
            // A retry of a chunk that ended mid-unit.
            s.chunk((i * size) as u32, c).expect("retry");
        }
        let info = s.commit().expect("commit");
        assert_eq!(info.length as usize, img.len());
        assert_eq!(s.image().expect("active").bytes(), &img[..]);
    }
    // A length that is no multiple of the write size is taken; its
    // image (no valid one has it) is refused at commit, not before.
    let mut s = store();
    let odd = &img[..101];
    s.begin(101, crate::protocol::table_crc(odd))
        .expect("begin");
    s.chunk(0, &odd[..50]).expect("chunk");
    assert_eq!(s.chunk(50, &odd[50..]), Ok(()));
    assert_eq!(s.chunk(101, &[0]), Err(ErrorCode::BadValue), "past the end");
    assert_eq!(
        s.chunk(40, &odd[40..60]),
        Err(ErrorCode::Sequence),
        "overlap"
    );
    assert_eq!(s.chunk(u32::MAX, &[0; 4]), Err(ErrorCode::Sequence));
    assert_eq!(s.commit(), Err(ErrorCode::BadTable));
    assert!(s.info().is_none());
}

#[test]
fn ram_flash_is_nor_flash() {
    let mut f = RamFlash::erased(vec![0u8; 8192]);
    f.write(0, &[0x0f, 0xff, 0xff, 0xff]).expect("write");
    assert!(
        f.write(0, &[0xf0, 0xff, 0xff, 0xff]).is_err(),
        "0 → 1 needs an erase"
    );
    assert!(
        f.write(0, &[0x0f, 0x00, 0xff, 0xff]).is_err(),
        "a unit is programmed once, even if only bits 1 → 0 change"
    );
    assert!(f.write(2, &[0; 4]).is_err(), "unaligned");
    assert!(f.erase(0, 100).is_err(), "unaligned erase");
    f.erase(0, 4096).expect("erase");
    f.write(0, &[0xf0, 0xff, 0xff, 0xff]).expect("after erase");
}
