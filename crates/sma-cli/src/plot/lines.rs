//! The data side of a plot: splitting samples into continuous pieces (at
//! resets, jumps and missing values), clipping polylines to the axes, and
//! thinning long records.

/// At most `n` points, evenly picked, so big logs plot quickly and small.
pub fn thin<T: Copy>(points: &[T], n: usize) -> Vec<T> {
    if points.len() <= n {
        return points.to_vec();
    }
    (0..n)
        .map(|i| points[i * (points.len() - 1) / (n - 1)])
        .collect()
}

/// A polyline: points joined in order, in data coordinates.
pub type Polyline = Vec<(f64, f64)>;

/// A consecutive step longer than this many times the median step of a log
/// is a jump (a reset the log did not record), not a path.
pub(super) const GAP_STEPS: f64 = 4.0;

/// Splits the samples at times `t` into continuous pieces, as index ranges,
/// each with the episode it belongs to (the index into `starts` of the last
/// start at or before it; `None` before the first). A piece ends where
///
/// * an episode or case starts (`starts`: plant times, in any order; the
///   sample at or after a start begins the new piece): a reset moves the
///   wire from one state to another without a physical path between them;
/// * a sample is not `drawable` (a field not finite, or missing), which is
///   left out;
/// * time runs backwards or jumps by more than [`GAP_STEPS`] median steps.
///
/// Pieces of one sample are kept (a reached goal can be one sample).
pub fn continuous(
    t: &[f64],
    starts: &[f64],
    drawable: impl Fn(usize) -> bool,
) -> Vec<(Option<usize>, std::ops::Range<usize>)> {
    let mut starts: Vec<f64> = starts.iter().copied().filter(|s| s.is_finite()).collect();
    starts.sort_by(f64::total_cmp);
    let mut steps: Vec<f64> = t
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|d| d.is_finite() && *d > 0.0)
        .collect();
    let gap = if steps.is_empty() {
        f64::INFINITY
    } else {
        let mid = steps.len() / 2;
        let (_, median, _) = steps.select_nth_unstable_by(mid, f64::total_cmp);
        *median * GAP_STEPS
    };
    let episode = |t: f64| starts.partition_point(|&s| s <= t).checked_sub(1);
    let mut pieces: Vec<(Option<usize>, std::ops::Range<usize>)> = Vec::new();
    let mut open = false;
    for i in 0..t.len() {
        if !(t[i].is_finite() && drawable(i)) {
            open = false;
            continue;
        }
        let e = episode(t[i]);
        let joins = open && {
            let dt = t[i] - t[i - 1];
            dt >= 0.0 && dt <= gap && episode(t[i - 1]) == e
        };
        if joins {
            pieces.last_mut().expect("an open piece").1.end = i + 1;
        } else {
            pieces.push((e, i..i + 1));
        }
        open = true;
    }
    pieces
}

/// The part of segment `a`–`b` inside the rectangle `x` × `y`
/// (Liang–Barsky), if any.
pub(super) fn clip_segment(
    a: (f64, f64),
    b: (f64, f64),
    x: (f64, f64),
    y: (f64, f64),
) -> Option<((f64, f64), (f64, f64))> {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    for (p, q) in [
        (-dx, a.0 - x.0),
        (dx, x.1 - a.0),
        (-dy, a.1 - y.0),
        (dy, y.1 - a.1),
    ] {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
        } else {
            let r = q / p;
            if p < 0.0 {
                t0 = t0.max(r);
            } else {
                t1 = t1.min(r);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    let at = |t: f64| {
        (
            (a.0 + t * dx).clamp(x.0, x.1),
            (a.1 + t * dy).clamp(y.0, y.1),
        )
    };
    Some((at(t0), at(t1)))
}

/// `line` cut to the rectangle `x` × `y`: the pieces inside it (a line that
/// leaves and comes back is two pieces). Non-finite points end a piece.
pub fn clip(line: &[(f64, f64)], x: (f64, f64), y: (f64, f64)) -> Vec<Polyline> {
    let inside = |p: (f64, f64)| (x.0..=x.1).contains(&p.0) && (y.0..=y.1).contains(&p.1);
    let mut out: Vec<Polyline> = Vec::new();
    let mut current: Polyline = Vec::new();
    let flush = |current: &mut Polyline, out: &mut Vec<Polyline>| {
        if !current.is_empty() {
            out.push(std::mem::take(current));
        }
    };
    if line.len() == 1 && inside(line[0]) {
        return vec![line.to_vec()];
    }
    for w in line.windows(2) {
        let (a, b) = (w[0], w[1]);
        let finite = a.0.is_finite() && a.1.is_finite() && b.0.is_finite() && b.1.is_finite();
        match clip_segment(a, b, x, y).filter(|_| finite) {
            Some((p, q)) => {
                if current.last() != Some(&p) {
                    flush(&mut current, &mut out);
                    current.push(p);
                }
                current.push(q);
                if q != b {
                    flush(&mut current, &mut out);
                }
            }
            None => flush(&mut current, &mut out),
        }
    }
    flush(&mut current, &mut out);
    out
}

/// `n` indices evenly spread over `0..len`, first and last included.
pub(super) fn spread(len: usize, n: usize) -> Vec<usize> {
    match (len, n) {
        (0, _) | (_, 0) => Vec::new(),
        _ if len <= n => (0..len).collect(),
        (_, 1) => vec![0],
        _ => (0..n).map(|i| i * (len - 1) / (n - 1)).collect(),
    }
}

/// Thins each polyline so that all of them have at most `max` points
/// together, each in proportion to its length (and keeping its ends).
pub(super) fn thin_lines(lines: Vec<Polyline>, max: usize) -> Vec<Polyline> {
    let total: usize = lines.iter().map(Vec::len).sum();
    if total <= max {
        return lines;
    }
    lines
        .into_iter()
        .map(|l| {
            let keep = (l.len() * max / total).max(2);
            thin(&l, keep)
        })
        .collect()
}
