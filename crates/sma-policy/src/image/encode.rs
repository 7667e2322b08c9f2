//! A policy's image (`std`): [`encode`], checked as a device checks it.

use super::*;

/// Why a policy has no image.
#[cfg(feature = "std")]
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EncodeError {
    /// A grid has more nodes than the image's 16-bit count holds.
    #[error("{} has {count} nodes; an image holds at most {}", .grid.field(), u16::MAX)]
    Count {
        /// Which grid.
        grid: layout::Grid,
        /// Its nodes.
        count: usize,
    },
    /// More distinct rows than the image's 16-bit row index names.
    #[error("the table has {0} distinct rows; an image holds at most {max}", max = u16::MAX)]
    Rows(usize),
    /// The image would be longer than its 32-bit length holds
    /// (`usize::MAX`: longer than a `usize`).
    #[error("the image would be {0} bytes; at most {max} fit", max = u32::MAX)]
    Length(usize),
    /// The table, as the image's `f32` values hold it, breaks the rules (for
    /// instance two nodes that differ in `f64` but not in `f32`).
    #[error("as an image: {0}")]
    Layout(Invalid),
    /// `metadata.fast` does not hold as the image's `f32` values (not
    /// finite and positive, or 0 when rounded to `f32`).
    #[error("as an image: {0}")]
    Fast(ImageError),
    /// The policy's model is refused as the image's model block.
    #[error("the policy's model: {0}")]
    Model(sma_model::ParamError),
    /// The policy's resistance-to-strain map (`metadata.sensing`) is
    /// refused as the image's sensing block.
    #[error("the policy's sensing map (metadata.sensing): {0}")]
    Sensing(SensingError),
}

/// The image of a policy (`std`), checked as a device would check it: a
/// policy whose counts do not fit the header, or whose grids in `f32` break
/// the rules, is refused rather than written wrong. Each distinct row (a
/// state cell's actions over the goal nodes) is stored once, with the
/// fewest bits per entry that name every action.
#[cfg(feature = "std")]
pub fn encode(policy: &crate::policy::Policy) -> Result<Vec<u8>, EncodeError> {
    let grids = [
        &policy.strain_nodes,
        &policy.second_nodes,
        &policy.goal_nodes,
        &policy.action_voltages_v,
    ];
    let mut counts = [0u16; 4];
    for ((grid, nodes), count) in layout::Grid::ALL.into_iter().zip(grids).zip(&mut counts) {
        *count = u16::try_from(nodes.len()).map_err(|_| EncodeError::Count {
            grid,
            count: nodes.len(),
        })?;
    }
    let goals = policy.goal_nodes.len();
    let cells = policy.as_ref().state_cells();
    let need = cells * goals;
    if policy.table.len() != need || goals == 0 {
        return Err(EncodeError::Layout(Invalid::Entries {
            found: policy.table.len(),
            need,
        }));
    }
    let (rows, index) = distinct_rows(&policy.table, goals, cells)?;
    let actions = policy.action_voltages_v.len();
    if let Some((index, &value)) = policy
        .table
        .iter()
        .enumerate()
        .find(|&(_, &a)| usize::from(a) >= actions)
    {
        return Err(EncodeError::Layout(Invalid::Action {
            index,
            value,
            actions,
        }));
    }
    let bits = bits_for(actions);
    let block = Some(ModelBlock::of_config(&policy.metadata.model));
    let sensing = policy.metadata.sensing.as_ref().map(|m| SensingBlock {
        estimator: m.estimator,
        guard: m.guard(),
    });
    let knots = sensing.as_ref().and_then(|s| s.estimator.knots);
    if let Some(s) = &sensing {
        // Refused by field before anything is written.
        SensingBlock::from_values(&s.values()).map_err(EncodeError::Sensing)?;
    }
    if let Some(k) = &knots {
        super::sensing::knots_from_values(&super::sensing::knots_values(k))
            .map_err(EncodeError::Sensing)?;
    }
    let shape = Shape {
        counts: counts.map(usize::from),
        directional: policy.directional,
        rows: rows.len(),
        bits,
        model: block.is_some(),
        sensing: sensing.is_some(),
        knots: knots.is_some(),
    };
    let total = shape.image_len().ok_or(EncodeError::Length(usize::MAX))?;
    let total_u32 = u32::try_from(total).map_err(|_| EncodeError::Length(total))?;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    let mut flags = 0;
    if policy.directional {
        flags |= FLAG_DIRECTIONAL;
    }
    if policy.space == crate::Space::TemperatureStrain {
        flags |= FLAG_TEMPERATURE;
    }
    if policy.metadata.fast.is_some() {
        flags |= FLAG_FAST;
    }
    if block.is_some() {
        flags |= FLAG_MODEL;
    }
    if sensing.is_some() {
        flags |= FLAG_SENSING;
    }
    if knots.is_some() {
        flags |= FLAG_KNOTS;
    }
    out.extend_from_slice(&flags.to_le_bytes());
    out.extend_from_slice(&total_u32.to_le_bytes());
    for c in counts {
        out.extend_from_slice(&c.to_le_bytes());
    }
    let m = &policy.metadata;
    out.extend_from_slice(&((m.tolerance_pct / 100.0) as f32).to_le_bytes());
    out.extend_from_slice(&(m.hold_s as f32).to_le_bytes());
    out.extend_from_slice(&(m.model.supply.max_voltage_v as f32).to_le_bytes());
    out.extend_from_slice(&m.seed.to_le_bytes());
    let episodes = u32::try_from(m.episodes).unwrap_or(u32::MAX);
    out.extend_from_slice(&episodes.to_le_bytes());
    out.extend_from_slice(&(rows.len() as u16).to_le_bytes());
    out.push(bits);
    out.resize(FAST_TAU_OFFSET, 0);
    if let Some(fast) = &m.fast {
        out.extend_from_slice(&(fast.tau_s as f32).to_le_bytes());
        out.extend_from_slice(&(fast.dwell_s as f32).to_le_bytes());
    }
    out.resize(HEADER_LEN, 0);
    if let Some(block) = &block {
        for v in block.values() {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    if let Some(s) = &sensing {
        for v in s.values() {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    if let Some(k) = &knots {
        for v in super::sensing::knots_values(k) {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    for grid in grids {
        for &x in grid.iter() {
            out.extend_from_slice(&(x as f32).to_le_bytes());
        }
    }
    for id in index {
        out.extend_from_slice(&id.to_le_bytes());
    }
    // The rows as one LSB-first bit stream.
    let mut packed = vec![0u8; shape.row_bytes().unwrap_or(0)];
    let mut bit = 0usize;
    for &a in rows.iter().flat_map(|r| r.iter()) {
        for k in 0..usize::from(bits) {
            if a >> k & 1 == 1 {
                packed[(bit + k) / 8] |= 1 << ((bit + k) % 8);
            }
        }
        bit += usize::from(bits);
    }
    out.extend_from_slice(&packed);
    out.resize(total - 4, 0);
    let crc = crc32(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    // The device's own check, on the bytes as written.
    match Image::parse(&out) {
        Ok(_) => Ok(out),
        Err(ImageError::Layout(e)) => Err(EncodeError::Layout(e)),
        Err(e @ ImageError::Fast { .. }) => Err(EncodeError::Fast(e)),
        Err(ImageError::Model(e)) => Err(EncodeError::Model(e)),
        Err(ImageError::Sensing(e)) => Err(EncodeError::Sensing(e)),
        Err(e) => unreachable!("encode wrote an image its parser refuses: {e}"),
    }
}

/// The same table as a format-2 image (`std`): `image` (checked) without
/// its model and sensing blocks, for a device that reads format 2 only, or to run a
/// table alone on one that reads both (a format-2 table runs the table's
/// approach without the policy's model beside the wire).
pub fn as_version_2(image: &[u8]) -> Result<Vec<u8>, ImageError> {
    let image = Image::parse(image)?;
    let bytes = image.bytes();
    let start = image.shape().grids_offset();
    let mut b = bytes[..HEADER_LEN].to_vec();
    b.extend_from_slice(&bytes[start..bytes.len() - 4]);
    b[8..10].copy_from_slice(&2u16.to_le_bytes());
    let flags = u16_at(&b, 10) & !VERSION_3_FLAGS;
    b[10..12].copy_from_slice(&flags.to_le_bytes());
    let n = u32::try_from(b.len() + 4).unwrap_or(u32::MAX);
    b[12..16].copy_from_slice(&n.to_le_bytes());
    let crc = crc32(&b);
    b.extend_from_slice(&crc.to_le_bytes());
    Ok(b)
}

/// The distinct rows of `table` (`goals` entries each), in order of first
/// use, and the row of each of its `cells` state cells.
fn distinct_rows(
    table: &[u16],
    goals: usize,
    cells: usize,
) -> Result<(Vec<&[u16]>, Vec<u16>), EncodeError> {
    let mut seen: std::collections::HashMap<&[u16], u16> = std::collections::HashMap::new();
    let mut rows: Vec<&[u16]> = Vec::new();
    let mut index = Vec::with_capacity(cells);
    for row in table.chunks_exact(goals) {
        let next = rows.len();
        let id = match seen.get(row) {
            Some(&id) => id,
            None => {
                // The header counts rows in a `u16`.
                let id = u16::try_from(next)
                    .ok()
                    .filter(|&id| id < u16::MAX)
                    .ok_or(EncodeError::Rows(next + 1))?;
                seen.insert(row, id);
                rows.push(row);
                id
            }
        };
        index.push(id);
    }
    Ok((rows, index))
}
