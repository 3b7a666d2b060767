//! The MAVLink frame checksum (CRC-16/MCRF4XX, which MAVLink calls X.25: reflected
//! polynomial 0x8408, initial value 0xFFFF), over a frame's bytes after the marker and then
//! the message's CRC_EXTRA byte. It gives the value of the mavlink crate's `calculate_crc`
//! four bytes per step (slicing by four) instead of one, for the controller's decoder and
//! the SITL's encoder, which check and write every frame of a thousand vehicles.

/// `TABLES[0]` is the byte-at-a-time table; `TABLES[k][i]` is `i`'s remainder after `k`
/// further zero bytes.
const TABLES: [[u16; 256]; 4] = tables();

const fn tables() -> [[u16; 256]; 4] {
    let mut t = [[0u16; 256]; 4];
    let mut i = 0;
    while i < 256 {
        let mut c = i as u16;
        let mut bit = 0;
        while bit < 8 {
            c = if c & 1 != 0 { (c >> 1) ^ 0x8408 } else { c >> 1 };
            bit += 1;
        }
        t[0][i] = c;
        i += 1;
    }
    let mut k = 1;
    while k < 4 {
        let mut i = 0;
        while i < 256 {
            let prev = t[k - 1][i];
            t[k][i] = (prev >> 8) ^ t[0][(prev & 0xFF) as usize];
            i += 1;
        }
        k += 1;
    }
    t
}

/// The CRC of `data` continued from `crc`. (Inline: compiled in the crates that check
/// frames, which the dev profile optimizes, where this crate is not.)
#[inline]
fn update(mut crc: u16, data: &[u8]) -> u16 {
    let mut chunks = data.chunks_exact(4);
    for c in &mut chunks {
        let v = u32::from(crc) ^ u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
        crc = TABLES[3][(v & 0xFF) as usize]
            ^ TABLES[2][((v >> 8) & 0xFF) as usize]
            ^ TABLES[1][((v >> 16) & 0xFF) as usize]
            ^ TABLES[0][(v >> 24) as usize];
    }
    for &b in chunks.remainder() {
        crc = (crc >> 8) ^ TABLES[0][((crc ^ u16::from(b)) & 0xFF) as usize];
    }
    crc
}

/// The checksum of a frame: `data` is the frame from the byte after its marker up to its
/// checksum, `extra` the message's CRC_EXTRA.
#[inline]
pub fn frame_crc(data: &[u8], extra: u8) -> u16 {
    update(update(0xFFFF, data), &[extra])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_check_value_is_that_of_crc_16_mcrf4xx() {
        // The catalogue's check: the CRC of "123456789" (no extra byte).
        assert_eq!(update(0xFFFF, b"123456789"), 0x6F91);
        for n in 0..9 {
            // Every split of the input between the four-byte steps and the tail.
            assert_eq!(update(update(0xFFFF, &b"123456789"[..n]), &b"123456789"[n..]), 0x6F91);
        }
    }
}
