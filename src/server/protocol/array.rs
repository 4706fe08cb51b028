//! Arrays on the wire: `{dtype, shape, data}` with `data` the little-endian, C-order bytes.

use serde::de::{self, Deserializer};
use serde::{Deserialize, Serialize};

use super::strict;
use super::{ErrorCode, ProtocolError};

/// Element type of an [`NdArray`] (little-endian, C order on the wire).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DType {
    /// IEEE 754 binary32, 4 bytes.
    Float32,
    /// IEEE 754 binary64, 8 bytes.
    Float64,
    /// One byte, 0 (false) or 1 (true).
    Bool,
    /// Signed 32-bit integer, 4 bytes.
    Int32,
    /// Signed 64-bit integer, 8 bytes.
    Int64,
    /// Unsigned 8-bit integer, 1 byte.
    Uint8,
}

impl DType {
    /// Every dtype, in the order PROTOCOL.md lists them.
    pub const ALL: [DType; 6] = [
        Self::Float32,
        Self::Float64,
        Self::Bool,
        Self::Int32,
        Self::Int64,
        Self::Uint8,
    ];

    /// Bytes per element.
    pub fn item_size(self) -> usize {
        match self {
            Self::Bool | Self::Uint8 => 1,
            Self::Float32 | Self::Int32 => 4,
            Self::Float64 | Self::Int64 => 8,
        }
    }

    /// The wire spelling.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Float32 => "float32",
            Self::Float64 => "float64",
            Self::Bool => "bool",
            Self::Int32 => "int32",
            Self::Int64 => "int64",
            Self::Uint8 => "uint8",
        }
    }
}

// By name only: serde's derive would also read `dtype: 5` as the enum's sixth variant.
impl<'de> Deserialize<'de> for DType {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = strict::string(d)?;
        Self::ALL
            .into_iter()
            .find(|t| t.as_str() == name)
            .ok_or_else(|| {
                de::Error::custom(format!(
                    "unknown dtype {:?}; expected one of float32, float64, bool, int32, int64, \
                     uint8",
                    name.chars().take(32).collect::<String>()
                ))
            })
    }
}

/// A dense array as a binary blob: `{dtype, shape, data}` with `data` the little-endian,
/// C-order (row-major) element bytes as msgpack `bin`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NdArray {
    /// Element type.
    pub dtype: DType,
    /// Extent of each axis; the element count is their product (1 for `[]`).
    pub shape: Vec<u64>,
    /// `product(shape) * dtype.item_size()` bytes (msgpack bin only).
    #[serde(
        serialize_with = "serde_bytes::serialize",
        deserialize_with = "strict::bin"
    )]
    pub data: Vec<u8>,
}

impl NdArray {
    /// A float32 array of `shape` from `values` (the caller keeps `values.len()` equal to the
    /// product of `shape`).
    pub fn from_f32(shape: Vec<u64>, values: &[f32]) -> Self {
        let mut data = Vec::with_capacity(values.len() * 4);
        for v in values {
            data.extend_from_slice(&v.to_le_bytes());
        }
        Self {
            dtype: DType::Float32,
            shape,
            data,
        }
    }

    /// A float64 array of `shape` from `values`.
    pub fn from_f64(shape: Vec<u64>, values: &[f64]) -> Self {
        let mut data = Vec::with_capacity(values.len() * 8);
        for v in values {
            data.extend_from_slice(&v.to_le_bytes());
        }
        Self {
            dtype: DType::Float64,
            shape,
            data,
        }
    }

    /// A bool array of `shape` from `values`.
    pub fn from_bool(shape: Vec<u64>, values: &[bool]) -> Self {
        Self {
            dtype: DType::Bool,
            shape,
            data: values.iter().map(|&b| u8::from(b)).collect(),
        }
    }

    /// An int64 array of `shape` from `values`.
    pub fn from_i64(shape: Vec<u64>, values: &[i64]) -> Self {
        let mut data = Vec::with_capacity(values.len() * 8);
        for v in values {
            data.extend_from_slice(&v.to_le_bytes());
        }
        Self {
            dtype: DType::Int64,
            shape,
            data,
        }
    }

    /// Number of elements, or an error if the shape's product overflows.
    pub fn element_count(&self) -> Result<usize, ProtocolError> {
        self.shape.iter().try_fold(1usize, |acc, &d| {
            usize::try_from(d)
                .ok()
                .and_then(|d| acc.checked_mul(d))
                .ok_or_else(|| {
                    ProtocolError::new(
                        ErrorCode::InvalidArgument,
                        format!("array shape {:?} has too many elements", self.shape),
                    )
                })
        })
    }

    /// Checks that `data` has exactly the bytes `dtype` and `shape` call for.
    pub fn check_len(&self, name: &str) -> Result<usize, ProtocolError> {
        let count = self.element_count()?;
        let expected = count.checked_mul(self.dtype.item_size()).ok_or_else(|| {
            ProtocolError::new(
                ErrorCode::InvalidArgument,
                format!("{name}: array too large"),
            )
        })?;
        if self.data.len() != expected {
            return Err(ProtocolError::new(
                ErrorCode::InvalidArgument,
                format!(
                    "{name}: data has {} bytes but dtype {} and shape {:?} need {expected}",
                    self.data.len(),
                    self.dtype.as_str(),
                    self.shape
                ),
            ));
        }
        Ok(count)
    }

    /// Decodes a float32 array of exactly `shape` into `out` (resized), refusing other
    /// dtypes, shapes, byte counts and non-finite values (`name` is used in the messages).
    pub fn read_f32_into(
        &self,
        name: &str,
        shape: &[u64],
        out: &mut Vec<f32>,
    ) -> Result<(), ProtocolError> {
        if self.dtype != DType::Float32 {
            return Err(ProtocolError::new(
                ErrorCode::InvalidArgument,
                format!("{name}: dtype must be float32, got {}", self.dtype.as_str()),
            ));
        }
        if self.shape != shape {
            return Err(ProtocolError::new(
                ErrorCode::InvalidArgument,
                format!("{name}: shape must be {shape:?}, got {:?}", self.shape),
            ));
        }
        let count = self.check_len(name)?;
        out.clear();
        out.reserve(count);
        for (i, chunk) in self.data.chunks_exact(4).enumerate() {
            let v = f32::from_le_bytes([chunk[0], chunk[1], chunk[2], chunk[3]]);
            if !v.is_finite() {
                return Err(ProtocolError::new(
                    ErrorCode::InvalidArgument,
                    format!("{name}: element {i} is not finite ({v})"),
                ));
            }
            out.push(v);
        }
        Ok(())
    }

    /// The elements as f32 if the dtype is float32 and the byte count matches.
    pub fn to_f32(&self) -> Result<Vec<f32>, ProtocolError> {
        if self.dtype != DType::Float32 {
            return Err(ProtocolError::new(
                ErrorCode::InvalidArgument,
                format!("dtype must be float32, got {}", self.dtype.as_str()),
            ));
        }
        self.check_len("array")?;
        Ok(self
            .data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }

    /// The elements as bool if the dtype is bool, the byte count matches and every byte is 0/1.
    pub fn to_bool(&self) -> Result<Vec<bool>, ProtocolError> {
        if self.dtype != DType::Bool {
            return Err(ProtocolError::new(
                ErrorCode::InvalidArgument,
                format!("dtype must be bool, got {}", self.dtype.as_str()),
            ));
        }
        self.check_len("array")?;
        self.data
            .iter()
            .map(|&b| match b {
                0 => Ok(false),
                1 => Ok(true),
                other => Err(ProtocolError::new(
                    ErrorCode::InvalidArgument,
                    format!("bool array byte must be 0 or 1, got {other}"),
                )),
            })
            .collect()
    }
}
