//! The `.npy` format (NumPy format 1.0/2.0), little-endian, C order: the arrays inside `.npz`
//! datasets and the plain action and observation files of `waymark replay`.
//!
//! Readers convert on the way in (a float64 file reads as f32 data, a uint8 or float flag
//! array as booleans), because the files users have were written by many different scripts.
//! Errors are plain sentences; callers add the file and the array name.

use std::io::{Read, Write};
use std::path::Path;

const MAGIC: &[u8] = b"\x93NUMPY";

/// Element types this module reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    F32,
    F64,
    Bool,
    U8,
    I32,
    I64,
    /// Fixed-width UTF-32 text of this many characters (`<U{n}`).
    Unicode(usize),
}

impl Dtype {
    fn parse(descr: &str) -> Result<Dtype, String> {
        Ok(match descr {
            "<f4" => Dtype::F32,
            "<f8" => Dtype::F64,
            "|b1" => Dtype::Bool,
            "|u1" => Dtype::U8,
            "<i4" => Dtype::I32,
            "<i8" => Dtype::I64,
            d if d.starts_with("<U") => Dtype::Unicode(d[2..].parse().map_err(|_| format!("bad text dtype {d:?}"))?),
            d => {
                return Err(format!("dtype {d:?} is not supported (use float32, float64, bool, uint8, int32 or int64)"));
            }
        })
    }

    /// Bytes per element.
    pub fn width(self) -> usize {
        match self {
            Dtype::F32 | Dtype::I32 => 4,
            Dtype::F64 | Dtype::I64 => 8,
            Dtype::Bool | Dtype::U8 => 1,
            Dtype::Unicode(n) => 4 * n,
        }
    }
}

/// What the header of an array says.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Header {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
}

impl Header {
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn payload_bytes(&self) -> usize {
        self.len() * self.dtype.width()
    }

    /// (rows, cols) of a 1-D (one column) or 2-D array.
    pub fn matrix_shape(&self) -> Result<(usize, usize), String> {
        match self.shape.as_slice() {
            [n] => Ok((*n, 1)),
            [r, c] => Ok((*r, *c)),
            s => Err(format!("has shape {s:?}; one or two dimensions are expected")),
        }
    }
}

fn read_exact(r: &mut impl Read, buf: &mut [u8], what: &str) -> Result<(), String> {
    r.read_exact(buf).map_err(|e| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => format!("is truncated ({what} ends early)"),
        _ => format!("cannot be read: {e}"),
    })
}

/// Reads the magic, version and header dictionary.
pub fn read_header(r: &mut impl Read) -> Result<Header, String> {
    let mut start = [0u8; 8];
    read_exact(r, &mut start, "header")?;
    if &start[..6] != MAGIC {
        return Err("is not a .npy array (missing the NumPy magic bytes)".into());
    }
    let header_len = match start[6] {
        1 => {
            let mut n = [0u8; 2];
            read_exact(r, &mut n, "header")?;
            u16::from_le_bytes(n) as usize
        }
        2 | 3 => {
            let mut n = [0u8; 4];
            read_exact(r, &mut n, "header")?;
            u32::from_le_bytes(n) as usize
        }
        v => return Err(format!("has unsupported .npy format version {v}")),
    };
    let mut text = vec![0u8; header_len];
    read_exact(r, &mut text, "header")?;
    let text = String::from_utf8(text).map_err(|_| "has a header that is not text".to_string())?;
    parse_header_dict(&text)
}

fn parse_header_dict(header: &str) -> Result<Header, String> {
    let field = |key: &str| -> Result<&str, String> {
        let at = header.find(&format!("'{key}'")).ok_or_else(|| format!("has a header without '{key}'"))?;
        Ok(header[at + key.len() + 2..].trim_start().trim_start_matches(':').trim_start())
    };
    let descr = field("descr")?;
    let descr = descr.strip_prefix('\'').and_then(|d| d.split('\'').next()).ok_or("has a malformed 'descr'")?;
    let dtype = Dtype::parse(descr)?;
    if !field("fortran_order")?.starts_with("False") {
        return Err("is Fortran-ordered; only C order is supported".into());
    }
    let shape_text = field("shape")?;
    let inner = shape_text.strip_prefix('(').and_then(|s| s.split(')').next()).ok_or("has a malformed 'shape'")?;
    let shape = inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| format!("has a bad shape entry {s:?}")))
        .collect::<Result<Vec<_>, _>>()?;
    let bytes = shape.iter().try_fold(dtype.width(), |n, &d| n.checked_mul(d));
    if bytes.is_none_or(|b| b > isize::MAX as usize) {
        return Err(format!("has shape {shape:?}, more data than any file holds"));
    }
    Ok(Header { dtype, shape })
}

/// Anything after the data means the header lied about the shape.
fn ensure_consumed(r: &mut impl Read, header: &Header) -> Result<(), String> {
    let mut extra = [0u8; 1];
    if r.read(&mut extra).map_err(|e| format!("cannot be read: {e}"))? != 0 {
        return Err(format!("has more data than its shape {:?} holds", header.shape));
    }
    Ok(())
}

/// Values read per step of [`read_values`]: the most it allocates beyond the data present.
const READ_CHUNK: usize = 1 << 20;

/// `n` plain values, read in chunks so that the buffer grows only as data arrives: a header
/// that claims more rows than the file holds is a "truncated" error, not an allocation of its
/// claim (a `.npy` of a few bytes can claim terabytes).
fn read_values<T: bytemuck::Pod>(r: &mut impl Read, n: usize) -> Result<Vec<T>, String> {
    let mut values: Vec<T> = Vec::new();
    while values.len() < n {
        let filled = values.len();
        values.resize(filled + (n - filled).min(READ_CHUNK), T::zeroed());
        read_exact(r, bytemuck::cast_slice_mut(&mut values[filled..]), "data")?;
    }
    Ok(values)
}

fn read_payload(r: &mut impl Read, header: &Header) -> Result<Vec<u8>, String> {
    let bytes = read_values::<u8>(r, header.payload_bytes())?;
    ensure_consumed(r, header)?;
    Ok(bytes)
}

fn le_chunks<const N: usize>(bytes: &[u8]) -> impl Iterator<Item = [u8; N]> + '_ {
    bytes.chunks_exact(N).map(|c| c.try_into().expect("chunks_exact gives N bytes"))
}

/// The payload as f32 values: float32 as is, float64 rounded, integers converted.
pub fn read_f32(r: &mut impl Read, header: &Header) -> Result<Vec<f32>, String> {
    if header.dtype == Dtype::F32 {
        // The common case reads straight into the result, without a second copy.
        let mut data = read_values::<f32>(r, header.len())?;
        if cfg!(target_endian = "big") {
            data.iter_mut().for_each(|v| *v = f32::from_bits(v.to_bits().swap_bytes()));
        }
        ensure_consumed(r, header)?;
        return Ok(data);
    }
    let bytes = read_payload(r, header)?;
    Ok(match header.dtype {
        Dtype::F64 => le_chunks::<8>(&bytes).map(|c| f64::from_le_bytes(c) as f32).collect(),
        Dtype::Bool | Dtype::U8 => bytes.iter().map(|&b| f32::from(b)).collect(),
        Dtype::I32 => le_chunks::<4>(&bytes).map(|c| i32::from_le_bytes(c) as f32).collect(),
        Dtype::I64 => le_chunks::<8>(&bytes).map(|c| i64::from_le_bytes(c) as f32).collect(),
        Dtype::F32 => unreachable!("handled above"),
        Dtype::Unicode(_) => return Err("holds text where numbers are expected".into()),
    })
}

/// The payload as f64 values.
pub fn read_f64(r: &mut impl Read, header: &Header) -> Result<Vec<f64>, String> {
    if header.dtype == Dtype::F64 {
        let bytes = read_payload(r, header)?;
        return Ok(le_chunks::<8>(&bytes).map(f64::from_le_bytes).collect());
    }
    Ok(read_f32(r, header)?.into_iter().map(f64::from).collect())
}

/// The payload as flags: bool and uint8 as is, numbers as `!= 0`.
pub fn read_flags(r: &mut impl Read, header: &Header) -> Result<Vec<bool>, String> {
    match header.dtype {
        Dtype::Bool | Dtype::U8 => Ok(read_payload(r, header)?.into_iter().map(|b| b != 0).collect()),
        _ => Ok(read_f64(r, header)?.into_iter().map(|v| v != 0.0).collect()),
    }
}

/// The payload of a 0-d or 1-element text array.
pub fn read_text(r: &mut impl Read, header: &Header) -> Result<String, String> {
    let Dtype::Unicode(_) = header.dtype else {
        return Err("is not a text array".into());
    };
    if header.len() != 1 {
        return Err(format!("holds {} strings; one is expected", header.len()));
    }
    let bytes = read_payload(r, header)?;
    le_chunks::<4>(&bytes)
        .map(u32::from_le_bytes)
        .take_while(|&c| c != 0)
        .map(|c| char::from_u32(c).ok_or_else(|| "holds invalid UTF-32 text".to_string()))
        .collect()
}

/// A header for `descr` and `shape`, padded so the data starts on a 64-byte boundary.
fn header_bytes(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims = match shape {
        [] => String::new(),
        [n] => format!("{n},"),
        dims => dims.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", "),
    };
    let mut dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': ({dims}), }}");
    let unpadded = MAGIC.len() + 4 + dict.len() + 1;
    dict.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    dict.push('\n');
    let mut bytes = Vec::with_capacity(MAGIC.len() + 4 + dict.len());
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&[1, 0]);
    bytes.extend_from_slice(&(dict.len() as u16).to_le_bytes());
    bytes.extend_from_slice(dict.as_bytes());
    bytes
}

/// Writes a float32 array of `shape`.
pub fn write_f32(w: &mut impl Write, shape: &[usize], data: &[f32]) -> std::io::Result<()> {
    assert_eq!(shape.iter().product::<usize>(), data.len(), "array data does not match its shape");
    w.write_all(&header_bytes("<f4", shape))?;
    if cfg!(target_endian = "big") { data.iter().try_for_each(|v| w.write_all(&v.to_le_bytes())) } else { w.write_all(bytemuck::cast_slice(data)) }
}

/// Writes a float64 array of `shape`.
pub fn write_f64(w: &mut impl Write, shape: &[usize], data: &[f64]) -> std::io::Result<()> {
    assert_eq!(shape.iter().product::<usize>(), data.len(), "array data does not match its shape");
    w.write_all(&header_bytes("<f8", shape))?;
    data.iter().try_for_each(|v| w.write_all(&v.to_le_bytes()))
}

/// Writes a 1-D bool array.
pub fn write_flags(w: &mut impl Write, flags: &[bool]) -> std::io::Result<()> {
    w.write_all(&header_bytes("|b1", &[flags.len()]))?;
    let bytes: Vec<u8> = flags.iter().map(|&f| u8::from(f)).collect();
    w.write_all(&bytes)
}

/// Writes a 0-d text array (`str(np.load(f)[key])` gives the text back).
pub fn write_text(w: &mut impl Write, text: &str) -> std::io::Result<()> {
    let chars: Vec<char> = text.chars().collect();
    w.write_all(&header_bytes(&format!("<U{}", chars.len().max(1)), &[]))?;
    if chars.is_empty() {
        return w.write_all(&[0; 4]);
    }
    chars.iter().try_for_each(|&c| w.write_all(&(c as u32).to_le_bytes()))
}

/// A row-major `f64` matrix, as `waymark replay` reads actions and writes observations.
#[derive(Clone, Debug, PartialEq)]
pub struct Array2 {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f64>,
}

impl Array2 {
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }
}

/// Reads a 1-D (one row) or 2-D numeric `.npy` file.
pub fn read_file(path: &Path) -> Result<Array2, String> {
    let file = std::fs::File::open(path).map_err(|e| format!("{}: cannot open: {e}", path.display()))?;
    let mut r = std::io::BufReader::new(file);
    let parsed = read_header(&mut r).and_then(|header| {
        let (rows, cols) = match header.shape.as_slice() {
            [n] => (1, *n),
            _ => header.matrix_shape()?,
        };
        Ok(Array2 { rows, cols, data: read_f64(&mut r, &header)? })
    });
    parsed.map_err(|problem| format!("{} {problem}", path.display()))
}

/// Writes a 2-D float64 `.npy` file atomically.
pub fn write_file(path: &Path, array: &Array2) -> std::io::Result<()> {
    let mut bytes = Vec::new();
    write_f64(&mut bytes, &[array.rows, array.cols], &array.data)?;
    waymark_base::atomic::write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip_header(bytes: &[u8]) -> Header {
        read_header(&mut &bytes[..]).unwrap()
    }

    /// A header may claim any size; reading allocates only what the bytes present hold.
    #[test]
    fn a_header_claiming_more_than_the_file_holds_is_an_error_not_an_allocation() {
        for (descr, shape) in [("<f4", "(1000000000000, 29)"), ("<f8", "(4000000000, 8)"), ("|b1", "(900000000000,)")] {
            let dict = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
            let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
            bytes.extend_from_slice(&(dict.len() as u16).to_le_bytes());
            bytes.extend_from_slice(dict.as_bytes());
            bytes.extend_from_slice(&[0u8; 64]);
            let mut r = &bytes[..];
            let h = read_header(&mut r).unwrap();
            let err = match h.dtype {
                Dtype::Bool => read_flags(&mut r, &h).unwrap_err(),
                _ => read_f32(&mut r, &h).unwrap_err(),
            };
            assert!(err.contains("truncated"), "{descr} {shape}: {err}");
        }
        // A shape whose size overflows is refused at the header.
        let dict = "{'descr': '<f4', 'fortran_order': False, 'shape': (18446744073709551615, 4), }";
        let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
        bytes.extend_from_slice(&(dict.len() as u16).to_le_bytes());
        bytes.extend_from_slice(dict.as_bytes());
        assert!(read_header(&mut &bytes[..]).unwrap_err().contains("more data than any file holds"));
    }

    #[test]
    fn arrays_round_trip_with_conversions() {
        let mut bytes = Vec::new();
        write_f32(&mut bytes, &[2, 3], &[1.0, -2.5, 3.0, 0.0, 1e-9, f32::MAX]).unwrap();
        assert_eq!((bytes.len() - 24) % 64, 0, "data starts on a 64-byte boundary");
        let mut r = &bytes[..];
        let h = read_header(&mut r).unwrap();
        assert_eq!(h, Header { dtype: Dtype::F32, shape: vec![2, 3] });
        assert_eq!(read_f32(&mut r, &h).unwrap(), vec![1.0, -2.5, 3.0, 0.0, 1e-9, f32::MAX]);

        let mut flags = Vec::new();
        write_flags(&mut flags, &[true, false, true]).unwrap();
        let mut r = &flags[..];
        let h = read_header(&mut r).unwrap();
        assert_eq!(read_flags(&mut r, &h).unwrap(), vec![true, false, true]);

        let mut f8 = Vec::new();
        write_f64(&mut f8, &[2], &[0.0, 2.0]).unwrap();
        let mut r = &f8[..];
        let h = read_header(&mut r).unwrap();
        assert_eq!(read_flags(&mut r, &h).unwrap(), vec![false, true]);

        let mut text = Vec::new();
        write_text(&mut text, "{\"é\": 1}").unwrap();
        let mut r = &text[..];
        let h = read_header(&mut r).unwrap();
        assert_eq!(h.shape, Vec::<usize>::new());
        assert_eq!(read_text(&mut r, &h).unwrap(), "{\"é\": 1}");
    }

    #[test]
    fn bad_arrays_are_named_errors() {
        let mut bytes = Vec::new();
        write_f32(&mut bytes, &[4], &[1.0; 4]).unwrap();
        let h = round_trip_header(&bytes);
        let short = &bytes[..bytes.len() - 3];
        let mut r = short;
        read_header(&mut r).unwrap();
        assert!(read_f32(&mut r, &h).unwrap_err().contains("truncated"));
        let mut long = bytes.clone();
        long.push(0);
        let mut r = &long[..];
        read_header(&mut r).unwrap();
        assert!(read_f32(&mut r, &h).unwrap_err().contains("more data"));
        assert!(read_header(&mut &b"hello world"[..]).unwrap_err().contains("magic"));
        let complex = header_bytes("<c8", &[1]);
        assert!(read_header(&mut &complex[..]).unwrap_err().contains("not supported"));
    }
}
