//! A transfer into the inactive slot: [`PolicyStore::begin`], the chunks
//! in order, and [`PolicyStore::commit`] after every check.

use sma_policy::image::{HEADER_LEN, Image};

use super::{BEGUN, CRC, MAX_WRITE, MappedFlash, PolicyStore, Transfer, le, storage};
use crate::protocol::{ErrorCode, MAX_CHUNK, TableInfo};

impl<F: MappedFlash> PolicyStore<F> {
    /// Abandons a transfer in progress; its slot, begun and never
    /// committed, is no candidate.
    pub fn abort(&mut self) {
        self.transfer = None;
    }

    /// Starts a transfer of `length` bytes (any length from a header and a
    /// CRC up to [`capacity`](Self::capacity)) with CRC `crc32` into the
    /// inactive slot, which is erased here. A transfer in progress is
    /// abandoned.
    pub fn begin(&mut self, length: u32, crc32: u32) -> Result<(), ErrorCode> {
        self.transfer = None;
        if length < (HEADER_LEN + 4) as u32 || length > self.capacity() {
            return Err(ErrorCode::BadValue);
        }
        let slot = match self.active {
            Some((0, _)) => 1,
            _ => 0,
        };
        let start = self.slot_start(slot);
        self.flash
            .erase(start, start + self.slot_size)
            .map_err(storage)?;
        self.write_marker(self.marker(slot, 0), BEGUN)?;
        self.transfer = Some(Transfer {
            slot,
            length,
            crc32,
            next: 0,
            last: 0,
            head: [0xff; MAX_WRITE],
            tail: [0xff; MAX_WRITE],
            tail_len: 0,
        });
        Ok(())
    }

    /// Programs a marker unit: `word` in its first 4 bytes, `0xFF` after.
    fn write_marker(&mut self, offset: u32, word: u32) -> Result<(), ErrorCode> {
        let mut unit = [0xffu8; MAX_WRITE];
        unit[..4].copy_from_slice(&word.to_le_bytes());
        self.flash
            .write(offset, &unit[..Self::UNIT])
            .map_err(storage)
    }

    /// Whether `data` at `offset` is what the transfer received there
    /// (bytes in RAM or in flash).
    fn received(&self, t: &Transfer, offset: u32, data: &[u8]) -> bool {
        let w = F::WRITE_SIZE;
        let slot = self.slot_bytes(t.slot);
        let tail_start = t.next as usize - t.tail_len;
        data.iter().enumerate().all(|(i, &b)| {
            let p = offset as usize + i;
            let have = if p < w {
                t.head[p]
            } else if p >= tail_start {
                t.tail[p - tail_start]
            } else {
                slot[p]
            };
            have == b
        })
    }

    /// Writes the chunk at `offset`: chunks come in order, each continuing
    /// the last, of any length; the last chunk sent again is acknowledged
    /// without a second write (a retry after a lost reply). A chunk out of
    /// order or overlapping is [`ErrorCode::Sequence`]; an empty one, one
    /// longer than [`MAX_CHUNK`] or one past the announced length,
    /// [`ErrorCode::BadValue`]. A flash
    /// error abandons the transfer.
    pub fn chunk(&mut self, offset: u32, data: &[u8]) -> Result<(), ErrorCode> {
        let Some(t) = self.transfer.as_ref() else {
            return Err(ErrorCode::Sequence);
        };
        if data.len() > MAX_CHUNK {
            return Err(ErrorCode::BadValue);
        }
        let end = u32::try_from(data.len())
            .ok()
            .and_then(|len| offset.checked_add(len));
        if !data.is_empty() && offset == t.last && end == Some(t.next) {
            return if self.received(t, offset, data) {
                Ok(())
            } else {
                Err(ErrorCode::Sequence)
            };
        }
        if offset != t.next {
            return Err(ErrorCode::Sequence);
        }
        if data.is_empty() || end.is_none_or(|end| end > t.length) {
            return Err(ErrorCode::BadValue);
        }
        let mut t = *t;
        self.transfer = None;
        self.feed(&mut t, data)?;
        t.last = offset;
        self.transfer = Some(t);
        Ok(())
    }

    /// Takes `data` at `t.next`: the first unit into `t.head`, whole units
    /// into flash, the rest into `t.tail`. `t.next + data.len()` is within
    /// the image, so within the slot before its marker area.
    fn feed(&mut self, t: &mut Transfer, mut data: &[u8]) -> Result<(), ErrorCode> {
        let w = F::WRITE_SIZE;
        let base = self.slot_start(t.slot);
        let mut next = t.next as usize;
        if next < w {
            let n = (w - next).min(data.len());
            t.head[next..next + n].copy_from_slice(&data[..n]);
            next += n;
            data = &data[n..];
        }
        if t.tail_len > 0 && !data.is_empty() {
            let n = (w - t.tail_len).min(data.len());
            t.tail[t.tail_len..t.tail_len + n].copy_from_slice(&data[..n]);
            t.tail_len += n;
            next += n;
            data = &data[n..];
            if t.tail_len == w {
                let at = base + (next - w) as u32;
                self.flash.write(at, &t.tail[..w]).map_err(storage)?;
                t.tail_len = 0;
            }
        }
        let whole = data.len() - data.len() % w;
        if whole > 0 {
            // `next` is unit-aligned here: the head and the tail are full.
            self.flash
                .write(base + next as u32, &data[..whole])
                .map_err(storage)?;
            next += whole;
            data = &data[whole..];
        }
        if !data.is_empty() {
            t.tail[..data.len()].copy_from_slice(data);
            t.tail_len = data.len();
            next += data.len();
        }
        t.next = next as u32;
        Ok(())
    }

    /// Verifies the transferred image (every byte there, the announced
    /// CRC, the whole format) and makes it active.
    pub fn commit(&mut self) -> Result<TableInfo, ErrorCode> {
        let Some(mut t) = self.transfer.take() else {
            return Err(ErrorCode::Sequence);
        };
        if t.next != t.length {
            return Err(ErrorCode::BadTable);
        }
        let w = F::WRITE_SIZE;
        let base = self.slot_start(t.slot);
        if t.tail_len > 0 {
            // The last unit, padded; it ends at or before the marker area,
            // which is unit-aligned.
            t.tail[t.tail_len..w].fill(0xff);
            let at = base + t.next - t.tail_len as u32;
            self.flash.write(at, &t.tail[..w]).map_err(storage)?;
        }
        let n = t.length as usize;
        let bytes = self.slot_bytes(t.slot);
        // The CRC of the image without its last four bytes: the held first
        // unit, then flash (`n` ≥ a header and a CRC > `w`).
        let mut crc = CRC.digest();
        crc.update(&t.head[..w]);
        crc.update(&bytes[w..n - 4]);
        let crc = crc.finalize();
        if crc != t.crc32 || le(bytes, n - 4) != crc {
            return Err(ErrorCode::BadTable);
        }
        let generation = self
            .active
            .map_or(0, |(_, g)| g)
            .saturating_add(1)
            .min(u32::MAX - 1);
        self.write_marker(self.marker(t.slot, 2), generation)?;
        self.write_marker(self.marker(t.slot, 3), !generation)?;
        // The magic lands last (see the module docs).
        self.flash.write(base, &t.head[..w]).map_err(storage)?;
        match Image::parse(&self.slot_bytes(t.slot)[..n]) {
            Ok(image) if image.len() == n => {}
            _ => return Err(ErrorCode::BadTable),
        }
        self.active = self.scan();
        match self.info() {
            Some(info) if info.slot == t.slot => Ok(info),
            _ => Err(ErrorCode::Storage),
        }
    }
}
