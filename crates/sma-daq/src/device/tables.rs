//! Where a device keeps policy tables ([`Tables`]): on flash through a
//! [`PolicyStore`] (transfer, commit, verify), or nowhere ([`NoTables`]).

use sma_policy::image::Image;

use crate::protocol::{ErrorCode, TableInfo};
use crate::store::{MappedFlash, PolicyStore};

/// Where a device keeps policy tables: [`PolicyStore`] on flash, or
/// [`NoTables`].
pub trait Tables {
    /// Whether the device has tables at all ([`capability::POLICY_TABLE`](crate::protocol::capability::POLICY_TABLE)).
    const SUPPORTED: bool;
    /// `TableBegin`.
    fn begin(&mut self, length: u32, crc32: u32) -> Result<(), ErrorCode>;
    /// `TableChunk`.
    fn chunk(&mut self, offset: u32, data: &[u8]) -> Result<(), ErrorCode>;
    /// `TableCommit`.
    fn commit(&mut self) -> Result<TableInfo, ErrorCode>;
    /// The active table.
    fn info(&self) -> Option<TableInfo>;
    /// The active image.
    fn image(&self) -> Option<Image<'_>>;
    /// Whether a transfer is in progress.
    fn transferring(&self) -> bool;
    /// Abandons a transfer in progress (a new host connected).
    fn abort(&mut self);
}

/// A device without policy tables: their requests are refused with
/// [`ErrorCode::Unsupported`].
#[derive(Debug, Clone, Copy, Default)]
pub struct NoTables;

impl Tables for NoTables {
    const SUPPORTED: bool = false;
    fn begin(&mut self, _: u32, _: u32) -> Result<(), ErrorCode> {
        Err(ErrorCode::Unsupported)
    }
    fn chunk(&mut self, _: u32, _: &[u8]) -> Result<(), ErrorCode> {
        Err(ErrorCode::Unsupported)
    }
    fn commit(&mut self) -> Result<TableInfo, ErrorCode> {
        Err(ErrorCode::Unsupported)
    }
    fn info(&self) -> Option<TableInfo> {
        None
    }
    fn image(&self) -> Option<Image<'_>> {
        None
    }
    fn transferring(&self) -> bool {
        false
    }
    fn abort(&mut self) {}
}

impl<F: MappedFlash> Tables for PolicyStore<F> {
    const SUPPORTED: bool = true;
    fn begin(&mut self, length: u32, crc32: u32) -> Result<(), ErrorCode> {
        PolicyStore::begin(self, length, crc32)
    }
    fn chunk(&mut self, offset: u32, data: &[u8]) -> Result<(), ErrorCode> {
        PolicyStore::chunk(self, offset, data)
    }
    fn commit(&mut self) -> Result<TableInfo, ErrorCode> {
        PolicyStore::commit(self)
    }
    fn info(&self) -> Option<TableInfo> {
        PolicyStore::info(self)
    }
    fn image(&self) -> Option<Image<'_>> {
        PolicyStore::image(self)
    }
    fn transferring(&self) -> bool {
        PolicyStore::transferring(self)
    }
    fn abort(&mut self) {
        PolicyStore::abort(self);
    }
}
