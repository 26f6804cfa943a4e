//! A small named-tensor bag with safetensors bytes in and out. Used for weights on the wire and
//! for checkpoints; names are stable (a checkpoint written today loads next year).

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::BTreeMap;

#[derive(Clone, Debug, PartialEq)]
pub enum Data {
    F32(Vec<f32>),
    F64(Vec<f64>),
}

#[derive(Clone, Debug, PartialEq)]
pub struct NamedTensor {
    pub shape: Vec<usize>,
    pub data: Data,
}

/// What can go wrong reading a tensor bag.
#[derive(Debug, thiserror::Error)]
pub enum TensorError {
    /// The bytes are not a safetensors file.
    #[error("not a valid safetensors blob: {0}")]
    Format(String),
    /// A required tensor is absent.
    #[error("tensor `{0}` is missing")]
    Missing(String),
    /// A tensor has the wrong shape or dtype.
    #[error("tensor `{name}`: expected {expected}, found {found}")]
    Mismatch { name: String, expected: String, found: String },
    /// A tensor holds NaN or an infinity (a poisoned policy must not be resumed or served).
    #[error("tensor `{name}` holds a non-finite value ({value}) at index {index}")]
    NonFinite { name: String, index: usize, value: f64 },
}

/// Tensors by name, serialised in name order so the bytes are deterministic.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TensorBag(pub BTreeMap<String, NamedTensor>);

impl TensorBag {
    pub fn insert_f32(&mut self, name: impl Into<String>, shape: Vec<usize>, data: Vec<f32>) {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        self.0.insert(name.into(), NamedTensor { shape, data: Data::F32(data) });
    }

    pub fn insert_f64(&mut self, name: impl Into<String>, shape: Vec<usize>, data: Vec<f64>) {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        self.0.insert(name.into(), NamedTensor { shape, data: Data::F64(data) });
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let raw: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = self
            .0
            .iter()
            .map(|(name, t)| {
                let (dtype, bytes) = match &t.data {
                    Data::F32(v) => (Dtype::F32, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
                    Data::F64(v) => (Dtype::F64, v.iter().flat_map(|x| x.to_le_bytes()).collect()),
                };
                (name.clone(), dtype, t.shape.clone(), bytes)
            })
            .collect();
        let views: Vec<(String, TensorView<'_>)> = raw
            .iter()
            .map(|(n, d, s, b)| {
                let view = TensorView::new(*d, s.clone(), b).expect("shape and byte length agree by construction");
                (n.clone(), view)
            })
            .collect();
        safetensors::serialize(views, None).expect("in-memory serialisation of valid views cannot fail")
    }

    pub fn from_bytes(bytes: &[u8]) -> Result<TensorBag, TensorError> {
        let st = SafeTensors::deserialize(bytes).map_err(|e| TensorError::Format(e.to_string()))?;
        let mut bag = TensorBag::default();
        for (name, view) in st.tensors() {
            let shape = view.shape().to_vec();
            let data = match view.dtype() {
                Dtype::F32 => Data::F32(
                    view.data()
                        .chunks_exact(4)
                        .map(|c| f32::from_le_bytes(c.try_into().expect("chunk of 4")))
                        .collect(),
                ),
                Dtype::F64 => Data::F64(
                    view.data()
                        .chunks_exact(8)
                        .map(|c| f64::from_le_bytes(c.try_into().expect("chunk of 8")))
                        .collect(),
                ),
                other => {
                    return Err(TensorError::Mismatch {
                        name,
                        expected: "F32 or F64".into(),
                        found: format!("{other:?}"),
                    });
                }
            };
            bag.0.insert(name, NamedTensor { shape, data });
        }
        Ok(bag)
    }

    fn get(&self, name: &str) -> Result<&NamedTensor, TensorError> {
        self.0.get(name).ok_or_else(|| TensorError::Missing(name.into()))
    }

    /// The f32 tensor `name`, checked against `shape`.
    pub fn f32(&self, name: &str, shape: &[usize]) -> Result<&[f32], TensorError> {
        let t = self.get(name)?;
        match &t.data {
            Data::F32(v) if t.shape == shape => Ok(v),
            _ => Err(self.mismatch(name, "F32", shape)),
        }
    }

    /// The f64 tensor `name`, checked against `shape`.
    pub fn f64(&self, name: &str, shape: &[usize]) -> Result<&[f64], TensorError> {
        let t = self.get(name)?;
        match &t.data {
            Data::F64(v) if t.shape == shape => Ok(v),
            _ => Err(self.mismatch(name, "F64", shape)),
        }
    }

    /// Refuses a bag with a NaN or infinite value anywhere, naming the first.
    pub fn check_finite(&self) -> Result<(), TensorError> {
        for (name, t) in &self.0 {
            let bad = match &t.data {
                Data::F32(v) => v.iter().position(|x| !x.is_finite()).map(|i| (i, f64::from(v[i]))),
                Data::F64(v) => v.iter().position(|x| !x.is_finite()).map(|i| (i, v[i])),
            };
            if let Some((index, value)) = bad {
                return Err(TensorError::NonFinite { name: name.clone(), index, value });
            }
        }
        Ok(())
    }

    /// The shape of tensor `name`.
    pub fn shape(&self, name: &str) -> Result<&[usize], TensorError> {
        Ok(&self.get(name)?.shape)
    }

    fn mismatch(&self, name: &str, dtype: &str, shape: &[usize]) -> TensorError {
        let t = &self.0[name];
        let found_dtype = match t.data {
            Data::F32(_) => "F32",
            Data::F64(_) => "F64",
        };
        TensorError::Mismatch {
            name: name.into(),
            expected: format!("{dtype} {shape:?}"),
            found: format!("{found_dtype} {:?}", t.shape),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let mut b = TensorBag::default();
        b.insert_f32("a.w", vec![2, 3], vec![1., 2., 3., 4., 5., 6.]);
        b.insert_f64("n", vec![1], vec![7.5]);
        let bytes = b.to_bytes();
        assert_eq!(bytes, b.to_bytes(), "serialisation is deterministic");
        let back = TensorBag::from_bytes(&bytes).unwrap();
        assert_eq!(back, b);
        assert!(matches!(back.f32("a.w", &[3, 2]), Err(TensorError::Mismatch { .. })));
        assert!(matches!(back.f32("zzz", &[1]), Err(TensorError::Missing(_))));
        assert!(matches!(TensorBag::from_bytes(b"junk"), Err(TensorError::Format(_))));
    }
}
