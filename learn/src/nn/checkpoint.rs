//! Named tensors in safetensors files, written atomically (temp file + rename), with a string
//! metadata map (safetensors' `__metadata__`) for what is not a tensor.

use std::collections::HashMap;
use std::path::Path;

use candle_core::{Device, Tensor};

use super::NnError;

fn error(path: &Path, reason: impl std::fmt::Display) -> NnError {
    NnError::Checkpoint { path: path.display().to_string(), reason: reason.to_string() }
}

/// Writes `tensors` and `metadata` to `path`; a crash leaves the previous file intact.
pub fn save(path: &Path, tensors: &[(String, Tensor)], metadata: &HashMap<String, String>) -> Result<(), NnError> {
    let mut names = std::collections::HashSet::new();
    for (name, _) in tensors {
        if !names.insert(name) {
            return Err(error(path, format!("tensor name {name} used twice")));
        }
    }
    let views = tensors.iter().map(|(n, t)| (n.as_str(), t));
    let bytes = safetensors::serialize(views, Some(metadata.clone())).map_err(|e| error(path, e))?;
    waymark_base::atomic::write_atomic(path, &bytes).map_err(|e| error(path, e))
}

/// Tensors by name and the string metadata of a checkpoint file.
pub type Checkpoint = (HashMap<String, Tensor>, HashMap<String, String>);

/// Reads a file written by [`save`]: its tensors by name and its metadata. A truncated or
/// corrupt file is an error naming the file.
pub fn load(path: &Path) -> Result<Checkpoint, NnError> {
    let bytes = std::fs::read(path).map_err(|e| error(path, e))?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).map_err(|e| error(path, format!("not a valid safetensors file ({e})")))?;
    let metadata = header.metadata().clone().unwrap_or_default();
    let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu).map_err(|e| error(path, e))?;
    Ok((tensors, metadata))
}

/// A step counter as a checkpoint tensor: two exact f32 halves (candle's safetensors writer has
/// no u64), high 40 bits then low 24.
pub fn counter_tensor(count: u64) -> Result<Tensor, NnError> {
    super::tensor(vec![(count >> 24) as f32, (count & 0xff_ffff) as f32], 2)
}

/// The counter [`counter_tensor`] wrote; `name` is the tensor's, for the error.
pub fn counter_from(name: &str, tensor: &Tensor) -> Result<u64, NnError> {
    match tensor.flatten_all()?.to_vec1::<f32>()?.as_slice() {
        [hi, lo] => Ok(((*hi as u64) << 24) | *lo as u64),
        other => Err(NnError::Shape(format!("counter {name} has {} values, expected 2", other.len()))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_truncation_is_a_clear_error() {
        let dir = std::env::temp_dir().join(format!("waymark-ckpt-{}", std::process::id()));
        let path = dir.join("a.safetensors");
        let t = crate::nn::tensor(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0], (2, 3)).unwrap();
        let meta = HashMap::from([("step".to_string(), "7".to_string())]);
        save(&path, &[("w".to_string(), t.clone())], &meta).unwrap();
        let (tensors, got_meta) = load(&path).unwrap();
        assert_eq!(tensors["w"].to_vec2::<f32>().unwrap(), t.to_vec2::<f32>().unwrap());
        assert_eq!(got_meta, meta);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 5]).unwrap();
        let err = load(&path).unwrap_err().to_string();
        assert!(err.contains("a.safetensors"), "{err}");
        assert!(save(&path, &[("w".into(), t.clone()), ("w".into(), t)], &meta).is_err());
        std::fs::remove_dir_all(dir).unwrap();
    }

    /// Mutated checkpoint files give an error or tensors, never a panic.
    #[test]
    fn hostile_checkpoints_give_errors_never_panics() {
        let dir = std::env::temp_dir().join(format!("waymark-ckpt-hostile-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.safetensors");
        let t = crate::nn::tensor(vec![1.0, 2.0, 3.0, 4.0], (2, 2)).unwrap();
        save(&good, &[("a".to_string(), t.clone()), ("b".to_string(), t)], &HashMap::from([("step".to_string(), "3".to_string())])).unwrap();
        let path = dir.join("mutated.safetensors");
        for bytes in waymark_base::rng::mutations(&std::fs::read(&good).unwrap(), 300, 5) {
            std::fs::write(&path, &bytes).unwrap();
            if let Err(e) = std::panic::catch_unwind(|| load(&path).map(|_| ())).expect("loading must not panic") {
                assert!(e.to_string().contains("mutated.safetensors"), "{e}");
            }
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
