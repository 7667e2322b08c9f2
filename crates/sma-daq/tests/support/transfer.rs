//! Transfers into a [`PolicyStore`] as the protocol makes them, and the
//! store after a reset: what the store's tests share.

use sma_daq::protocol::{ErrorCode, TableInfo, table_crc};
use sma_daq::store::{MappedFlash, PolicyStore, marker_area};

use super::MAX_IMAGE;
use super::flash::TestFlash;

/// The store on a test flash of write unit `W` and erase unit `E`.
pub type Store<const W: usize, const E: usize> = PolicyStore<TestFlash<W, E>>;

/// Slot size for the geometry: the largest image and the markers, in whole
/// erase units, and `extra` more.
pub fn slot_size<const W: usize, const E: usize>(extra: usize) -> u32 {
    let need = MAX_IMAGE + marker_area(W);
    (E * (need.div_ceil(E) + extra)) as u32
}

/// Sends `img` in chunks of the sizes `chunks` (cycled), as the protocol
/// would: begin, chunks in order, commit. Stops at the first error.
pub fn send<F: MappedFlash>(
    s: &mut PolicyStore<F>,
    img: &[u8],
    chunks: &[usize],
) -> Result<TableInfo, ErrorCode> {
    send_chunks(s, img, chunks)?;
    s.commit()
}

/// [`send`] without the commit.
pub fn send_chunks<F: MappedFlash>(
    s: &mut PolicyStore<F>,
    img: &[u8],
    chunks: &[usize],
) -> Result<(), ErrorCode> {
    s.begin(img.len() as u32, table_crc(img))?;
    let mut offset = 0;
    for &size in chunks.iter().cycle() {
        if offset == img.len() {
            break;
        }
        let n = size.clamp(1, img.len() - offset);
        s.chunk(offset as u32, &img[offset..offset + n])?;
        offset += n;
    }
    Ok(())
}

/// A reset: the store over the flash as it is.
pub fn reboot<const W: usize, const E: usize>(s: Store<W, E>) -> Store<W, E> {
    let slot = s.slot_size();
    let mut flash = s.into_flash();
    flash.power_on();
    PolicyStore::open(flash, slot).expect("geometry")
}

/// The active image's bytes and generation.
pub fn active<F: MappedFlash>(s: &PolicyStore<F>) -> Option<(Vec<u8>, u32)> {
    let info = s.info()?;
    let bytes = s.image()?.bytes().to_vec();
    assert_eq!(info.length as usize, bytes.len());
    Some((bytes, info.generation))
}
