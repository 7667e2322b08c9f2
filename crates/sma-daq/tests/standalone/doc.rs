//! The text of `docs/standalone.md`: its fenced blocks, image hex and
//! `key value` fields.

/// A fenced block of the document: its first line's index and its lines
/// (without the fences).
pub struct Block<'a> {
    pub start: usize,
    pub lines: Vec<&'a str>,
}

/// The ```text blocks of `doc` whose first line starts with `head`.
pub fn blocks<'a>(doc: &'a str, head: &str) -> Vec<Block<'a>> {
    let lines: Vec<&str> = doc.lines().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        if lines[i] == "```text" && lines.get(i + 1).is_some_and(|l| l.starts_with(head)) {
            let start = i + 1;
            let end = (start..lines.len())
                .find(|&j| lines[j] == "```")
                .expect("a closed block");
            out.push(Block {
                start,
                lines: lines[start..end].to_vec(),
            });
            i = end;
        }
        i += 1;
    }
    out
}

/// An image block: `image NAME (N bytes)`, then 16 bytes a line.
pub fn image_block(name: &str, img: &[u8]) -> Vec<String> {
    let mut out = vec![format!("image {name} ({} bytes)", img.len())];
    for (i, row) in img.chunks(16).enumerate() {
        let hex: Vec<String> = row.iter().map(|b| format!("{b:02x}")).collect();
        out.push(format!("{:04x}: {}", i * 16, hex.join(" ")));
    }
    out
}

pub fn parse_image(block: &Block<'_>) -> (String, Vec<u8>) {
    let head = block.lines[0].strip_prefix("image ").expect("image line");
    let (name, _) = head.split_once(' ').expect("image NAME (N bytes)");
    let mut bytes = Vec::new();
    for line in &block.lines[1..] {
        let (_, hex) = line.split_once(": ").expect("OFFSET: bytes");
        bytes.extend(
            hex.split_whitespace()
                .map(|b| u8::from_str_radix(b, 16).expect("hex byte")),
        );
    }
    (name.to_string(), bytes)
}

/// The value after `key` in a line of `key value` pairs.
pub fn field<T: std::str::FromStr>(line: &str, key: &str) -> T {
    let mut words = line.split_whitespace();
    while let Some(w) = words.next() {
        if w == key {
            if let Some(v) = words.next().and_then(|v| v.parse().ok()) {
                return v;
            }
        }
    }
    panic!("{line:?}: no {key} value")
}
