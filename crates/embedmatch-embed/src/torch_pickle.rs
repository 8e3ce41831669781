//! Reader for PyTorch's legacy (pre-1.6, non-zip) `torch.save` format.
//!
//! Some pretrained weights are only published in this format, and the project never
//! runs Python at load time, so it is read here. A legacy file is a sequence of
//! pickles followed by raw storage bytes:
//!
//! 1. the magic number `0x1950a86a20f9469cfc6c` (a pickled long),
//! 2. the protocol version (1001),
//! 3. `sys_info`, a dict with `little_endian` and the C type sizes of the saver,
//! 4. the saved object (a state dict) in which every tensor is
//!    `torch._utils._rebuild_tensor_v2(storage, offset, size, stride, ...)` and every
//!    storage a persistent id `('storage', torch.FloatStorage, key, location, numel,
//!    view_metadata)`,
//! 5. the list of storage keys in the order their bytes follow,
//! 6. per storage: its element count as a little-endian `i64`, then its bytes.
//!
//! Only the pickle opcodes that `torch.save` emits for state dicts are interpreted;
//! anything else is an error naming the opcode and its byte offset, never a guess.

use std::collections::HashMap;

/// The first pickle of every legacy `torch.save` file.
const LEGACY_MAGIC: u128 = 0x1950a86a20f9469cfc6c;
/// The only protocol version legacy files ever used.
const LEGACY_PROTOCOL_VERSION: i64 = 1001;

#[derive(Debug, thiserror::Error)]
pub enum TorchPickleError {
    #[error("not a legacy PyTorch file: {0}")]
    NotLegacy(String),
    #[error("file is truncated: {0}")]
    Truncated(String),
    #[error("unsupported pickle opcode 0x{opcode:02x} at byte {offset}")]
    UnsupportedOpcode { opcode: u8, offset: usize },
    #[error("malformed pickle at byte {offset}: {message}")]
    Malformed { offset: usize, message: String },
    #[error("tensor `{name}`: {message}")]
    BadTensor { name: String, message: String },
    #[error("the saved object is not a dict of tensors: {0}")]
    NotStateDict(String),
}

/// Element type of a storage, from its pickled class name (`torch.FloatStorage`, …).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TorchDtype {
    F16,
    BF16,
    F32,
    F64,
    I64,
    I32,
    I16,
    I8,
    U8,
    Bool,
}

impl TorchDtype {
    fn from_storage_class(name: &str) -> Option<Self> {
        Some(match name {
            "HalfStorage" => Self::F16,
            "BFloat16Storage" => Self::BF16,
            "FloatStorage" => Self::F32,
            "DoubleStorage" => Self::F64,
            "LongStorage" => Self::I64,
            "IntStorage" => Self::I32,
            "ShortStorage" => Self::I16,
            "CharStorage" => Self::I8,
            "ByteStorage" => Self::U8,
            "BoolStorage" => Self::Bool,
            _ => return None,
        })
    }

    pub fn size_in_bytes(self) -> usize {
        match self {
            Self::F64 | Self::I64 => 8,
            Self::F32 | Self::I32 => 4,
            Self::F16 | Self::BF16 | Self::I16 => 2,
            Self::I8 | Self::U8 | Self::Bool => 1,
        }
    }
}

/// One tensor of a state dict, copied out contiguous (row-major) and little-endian.
#[derive(Clone, Debug, PartialEq)]
pub struct TorchTensor {
    pub name: String,
    pub dtype: TorchDtype,
    pub shape: Vec<usize>,
    pub data: Vec<u8>,
}

impl TorchTensor {
    /// The values as f32, for a tensor stored as f32.
    pub fn to_f32(&self) -> Option<Vec<f32>> {
        (self.dtype == TorchDtype::F32).then(|| {
            self.data
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect()
        })
    }
}

/// Reads every tensor of a legacy `torch.save` state dict, in the dict's order.
pub fn read_legacy_state_dict(bytes: &[u8]) -> Result<Vec<TorchTensor>, TorchPickleError> {
    let mut pos = 0usize;
    let magic = Unpickler::new(bytes, pos).run()?;
    pos = magic.end;
    match magic.value {
        Value::Int(v) if v as u128 == LEGACY_MAGIC => {}
        Value::BigInt(ref b) if big_int_u128(b) == Some(LEGACY_MAGIC) => {}
        _ => {
            return Err(TorchPickleError::NotLegacy(
                "the magic number is missing (a zip-format checkpoint or another file)".into(),
            ))
        }
    }
    let version = Unpickler::new(bytes, pos).run()?;
    pos = version.end;
    if version.value != Value::Int(LEGACY_PROTOCOL_VERSION) {
        return Err(TorchPickleError::NotLegacy(format!(
            "protocol version {:?}, expected {LEGACY_PROTOCOL_VERSION}",
            version.value
        )));
    }
    let sys_info = Unpickler::new(bytes, pos).run()?;
    pos = sys_info.end;
    check_sys_info(&sys_info.value)?;

    let object = Unpickler::new(bytes, pos).run()?;
    pos = object.end;
    let keys = Unpickler::new(bytes, pos).run()?;
    pos = keys.end;
    let keys = match keys.value {
        Value::List(items) => items
            .into_iter()
            .map(|k| match k {
                Value::Str(s) => Ok(s),
                other => Err(TorchPickleError::Malformed {
                    offset: object.end,
                    message: format!("storage key {other:?} is not a string"),
                }),
            })
            .collect::<Result<Vec<_>, _>>()?,
        other => {
            return Err(TorchPickleError::Malformed {
                offset: object.end,
                message: format!("storage key list expected, found {}", other.kind()),
            })
        }
    };

    let entries = state_dict_entries(object.value)?;
    let storages = read_storages(bytes, pos, &keys, &entries)?;
    entries
        .into_iter()
        .map(|(name, t)| t.materialise(name, &storages))
        .collect()
}

fn check_sys_info(v: &Value) -> Result<(), TorchPickleError> {
    let Value::Dict(items) = v else {
        return Err(TorchPickleError::NotLegacy("sys_info is not a dict".into()));
    };
    for (k, val) in items {
        if *k == Value::Str("little_endian".into()) && *val != Value::Bool(true) {
            return Err(TorchPickleError::NotLegacy(
                "saved on a big-endian machine, which is not supported".into(),
            ));
        }
    }
    Ok(())
}

/// A tensor as the pickle describes it: a view into a storage.
#[derive(Clone, Debug, PartialEq)]
struct TensorRef {
    storage_key: String,
    dtype: TorchDtype,
    storage_numel: usize,
    offset: usize,
    shape: Vec<usize>,
    stride: Vec<usize>,
}

impl TensorRef {
    fn materialise(
        &self,
        name: String,
        storages: &HashMap<String, &[u8]>,
    ) -> Result<TorchTensor, TorchPickleError> {
        let bad = |message: String| TorchPickleError::BadTensor {
            name: name.clone(),
            message,
        };
        let storage = storages
            .get(&self.storage_key)
            .ok_or_else(|| bad(format!("storage {} is not in the file", self.storage_key)))?;
        let elem = self.dtype.size_in_bytes();
        if self.shape.len() != self.stride.len() {
            return Err(bad("size and stride have different ranks".into()));
        }
        let numel = self
            .shape
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .ok_or_else(|| bad("element count overflows".into()))?;
        // The last element a view touches must lie inside its storage.
        if numel > 0 {
            let last = self
                .shape
                .iter()
                .zip(&self.stride)
                .try_fold(self.offset, |a, (&d, &s)| {
                    (d - 1).checked_mul(s).and_then(|x| a.checked_add(x))
                })
                .ok_or_else(|| bad("view extent overflows".into()))?;
            if last >= self.storage_numel {
                return Err(bad(format!(
                    "view reaches element {last} of a storage of {}",
                    self.storage_numel
                )));
            }
        }
        let mut data = Vec::with_capacity(numel * elem);
        let mut index = vec![0usize; self.shape.len()];
        for _ in 0..numel {
            let src = self.offset
                + index
                    .iter()
                    .zip(&self.stride)
                    .map(|(i, s)| i * s)
                    .sum::<usize>();
            data.extend_from_slice(&storage[src * elem..(src + 1) * elem]);
            for d in (0..index.len()).rev() {
                index[d] += 1;
                if index[d] < self.shape[d] {
                    break;
                }
                index[d] = 0;
            }
        }
        Ok(TorchTensor {
            name,
            dtype: self.dtype,
            shape: self.shape.clone(),
            data,
        })
    }
}

fn state_dict_entries(object: Value) -> Result<Vec<(String, TensorRef)>, TorchPickleError> {
    let items = match object {
        Value::Dict(items) => items,
        other => {
            return Err(TorchPickleError::NotStateDict(format!(
                "found {}",
                other.kind()
            )))
        }
    };
    items
        .into_iter()
        .map(|(k, v)| {
            let Value::Str(name) = k else {
                return Err(TorchPickleError::NotStateDict(format!(
                    "key {k:?} is not a string"
                )));
            };
            match v {
                Value::Tensor(t) => Ok((name, *t)),
                other => Err(TorchPickleError::NotStateDict(format!(
                    "`{name}` is a {}, not a tensor",
                    other.kind()
                ))),
            }
        })
        .collect()
}

/// Slices each storage's bytes out of the tail of the file, in key order.
fn read_storages<'a>(
    bytes: &'a [u8],
    mut pos: usize,
    keys: &[String],
    entries: &[(String, TensorRef)],
) -> Result<HashMap<String, &'a [u8]>, TorchPickleError> {
    let mut meta: HashMap<&str, (TorchDtype, usize)> = HashMap::new();
    for (_, t) in entries {
        meta.insert(&t.storage_key, (t.dtype, t.storage_numel));
    }
    let mut out = HashMap::new();
    for key in keys {
        let header = bytes.get(pos..pos + 8).ok_or_else(|| {
            TorchPickleError::Truncated(format!("storage {key} header at byte {pos} is missing"))
        })?;
        let numel = i64::from_le_bytes(header.try_into().unwrap_or([0; 8]));
        pos += 8;
        let Some(&(dtype, expected_numel)) = meta.get(key.as_str()) else {
            return Err(TorchPickleError::Malformed {
                offset: pos,
                message: format!("storage {key} is listed but no tensor uses it"),
            });
        };
        if numel < 0 || numel as usize != expected_numel {
            return Err(TorchPickleError::Malformed {
                offset: pos - 8,
                message: format!(
                    "storage {key} holds {numel} elements, the pickle says {expected_numel}"
                ),
            });
        }
        let len = expected_numel
            .checked_mul(dtype.size_in_bytes())
            .ok_or_else(|| TorchPickleError::Malformed {
                offset: pos,
                message: format!("storage {key} size overflows"),
            })?;
        let data = bytes.get(pos..pos.saturating_add(len)).ok_or_else(|| {
            TorchPickleError::Truncated(format!(
                "storage {key} needs {len} bytes at byte {pos}, the file has {}",
                bytes.len()
            ))
        })?;
        pos += len;
        out.insert(key.clone(), data);
    }
    Ok(out)
}

fn big_int_u128(le_twos_complement: &[u8]) -> Option<u128> {
    if le_twos_complement.len() > 16 || le_twos_complement.last().is_some_and(|b| b & 0x80 != 0) {
        return None;
    }
    let mut buf = [0u8; 16];
    buf[..le_twos_complement.len()].copy_from_slice(le_twos_complement);
    Some(u128::from_le_bytes(buf))
}

/// The subset of Python objects a state-dict pickle builds.
#[derive(Clone, Debug, PartialEq)]
enum Value {
    None,
    Bool(bool),
    Int(i64),
    /// A long too wide for i64: little-endian two's complement bytes.
    BigInt(Vec<u8>),
    Float(f64),
    Str(String),
    Bytes(Vec<u8>),
    Tuple(Vec<Value>),
    List(Vec<Value>),
    /// Insertion-ordered (a plain dict or an `OrderedDict`).
    Dict(Vec<(Value, Value)>),
    Global {
        module: String,
        name: String,
    },
    /// A storage persistent id, resolved.
    Storage {
        key: String,
        dtype: TorchDtype,
        numel: usize,
    },
    Tensor(Box<TensorRef>),
    /// Any other callable applied to arguments; kept opaque.
    Object {
        module: String,
        name: String,
    },
}

impl Value {
    fn kind(&self) -> &'static str {
        match self {
            Value::None => "None",
            Value::Bool(_) => "bool",
            Value::Int(_) | Value::BigInt(_) => "int",
            Value::Float(_) => "float",
            Value::Str(_) => "str",
            Value::Bytes(_) => "bytes",
            Value::Tuple(_) => "tuple",
            Value::List(_) => "list",
            Value::Dict(_) => "dict",
            Value::Global { .. } => "class",
            Value::Storage { .. } => "storage",
            Value::Tensor(_) => "tensor",
            Value::Object { .. } => "object",
        }
    }

    fn as_usize(&self) -> Option<usize> {
        match self {
            Value::Int(v) if *v >= 0 => Some(*v as usize),
            _ => None,
        }
    }
}

struct Finished {
    value: Value,
    /// Byte just after the STOP opcode.
    end: usize,
}

/// A stack machine for one pickle. The memo holds snapshots: a container fetched
/// from the memo after it was filled would appear empty, which state-dict pickles
/// never rely on (they memoise containers before filling and fetch only leaves).
struct Unpickler<'a> {
    bytes: &'a [u8],
    pos: usize,
    stack: Vec<Value>,
    marks: Vec<usize>,
    memo: HashMap<u32, Value>,
}

impl<'a> Unpickler<'a> {
    fn new(bytes: &'a [u8], pos: usize) -> Self {
        Self {
            bytes,
            pos,
            stack: Vec::new(),
            marks: Vec::new(),
            memo: HashMap::new(),
        }
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], TorchPickleError> {
        let bytes = self.bytes;
        let s = bytes
            .get(self.pos..self.pos.saturating_add(n))
            .ok_or_else(|| {
                TorchPickleError::Truncated(format!(
                    "pickle needs {n} bytes at byte {}, the file has {}",
                    self.pos,
                    bytes.len()
                ))
            })?;
        self.pos += n;
        Ok(s)
    }

    fn u8(&mut self) -> Result<u8, TorchPickleError> {
        Ok(self.take(1)?[0])
    }

    fn u16(&mut self) -> Result<u16, TorchPickleError> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    fn u32(&mut self) -> Result<u32, TorchPickleError> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn line(&mut self) -> Result<&'a str, TorchPickleError> {
        let start = self.pos;
        let rest = &self.bytes[start.min(self.bytes.len())..];
        let n = rest.iter().position(|&b| b == b'\n').ok_or_else(|| {
            TorchPickleError::Truncated(format!("unterminated text at byte {start}"))
        })?;
        self.pos += n + 1;
        std::str::from_utf8(&rest[..n]).map_err(|_| self.malformed(start, "text is not UTF-8"))
    }

    fn utf8(&mut self, n: usize) -> Result<Value, TorchPickleError> {
        let start = self.pos;
        let b = self.take(n)?;
        std::str::from_utf8(b)
            .map(|s| Value::Str(s.to_owned()))
            .map_err(|_| self.malformed(start, "string is not UTF-8"))
    }

    fn malformed(&self, offset: usize, message: &str) -> TorchPickleError {
        TorchPickleError::Malformed {
            offset,
            message: message.to_owned(),
        }
    }

    fn pop(&mut self, at: usize) -> Result<Value, TorchPickleError> {
        if self.marks.last().is_some_and(|&m| m >= self.stack.len()) {
            return Err(self.malformed(at, "pop across a mark"));
        }
        self.stack
            .pop()
            .ok_or_else(|| self.malformed(at, "stack underflow"))
    }

    fn pop_mark(&mut self, at: usize) -> Result<Vec<Value>, TorchPickleError> {
        let m = self
            .marks
            .pop()
            .ok_or_else(|| self.malformed(at, "no mark"))?;
        Ok(self.stack.split_off(m))
    }

    fn top(&mut self, at: usize) -> Result<&mut Value, TorchPickleError> {
        if self.marks.last().is_some_and(|&m| m >= self.stack.len()) {
            return Err(self.malformed(at, "no object above the mark"));
        }
        self.stack
            .last_mut()
            .ok_or_else(|| TorchPickleError::Malformed {
                offset: at,
                message: "stack underflow".into(),
            })
    }

    fn memo_put(&mut self, key: u32, at: usize) -> Result<(), TorchPickleError> {
        let v = self
            .stack
            .last()
            .cloned()
            .ok_or_else(|| self.malformed(at, "memoise with an empty stack"))?;
        self.memo.insert(key, v);
        Ok(())
    }

    fn memo_get(&mut self, key: u32, at: usize) -> Result<(), TorchPickleError> {
        let v = self
            .memo
            .get(&key)
            .cloned()
            .ok_or_else(|| self.malformed(at, &format!("memo entry {key} is missing")))?;
        self.stack.push(v);
        Ok(())
    }

    fn run(mut self) -> Result<Finished, TorchPickleError> {
        loop {
            let at = self.pos;
            let op = self.u8()?;
            match op {
                0x80 => {
                    // PROTO
                    let p = self.u8()?;
                    if p > 5 {
                        return Err(self.malformed(at, &format!("pickle protocol {p}")));
                    }
                }
                0x95 => {
                    // FRAME: a length hint only.
                    self.take(8)?;
                }
                b'.' => {
                    let value = self.pop(at)?;
                    return Ok(Finished {
                        value,
                        end: self.pos,
                    });
                }
                b'(' => self.marks.push(self.stack.len()),
                b'N' => self.stack.push(Value::None),
                0x88 => self.stack.push(Value::Bool(true)),
                0x89 => self.stack.push(Value::Bool(false)),
                b'J' => {
                    let v = self.u32()? as i32;
                    self.stack.push(Value::Int(v as i64));
                }
                b'K' => {
                    let v = self.u8()?;
                    self.stack.push(Value::Int(v as i64));
                }
                b'M' => {
                    let v = self.u16()?;
                    self.stack.push(Value::Int(v as i64));
                }
                0x8a => {
                    // LONG1
                    let n = self.u8()? as usize;
                    let b = self.take(n)?;
                    self.stack.push(long_from_bytes(b));
                }
                b'G' => {
                    let b = self.take(8)?;
                    let v = f64::from_be_bytes(b.try_into().unwrap_or([0; 8]));
                    self.stack.push(Value::Float(v));
                }
                b'X' => {
                    let n = self.u32()? as usize;
                    let v = self.utf8(n)?;
                    self.stack.push(v);
                }
                0x8c => {
                    let n = self.u8()? as usize;
                    let v = self.utf8(n)?;
                    self.stack.push(v);
                }
                b'C' => {
                    let n = self.u8()? as usize;
                    let b = self.take(n)?.to_vec();
                    self.stack.push(Value::Bytes(b));
                }
                b'B' => {
                    let n = self.u32()? as usize;
                    let b = self.take(n)?.to_vec();
                    self.stack.push(Value::Bytes(b));
                }
                b')' => self.stack.push(Value::Tuple(Vec::new())),
                b't' => {
                    let items = self.pop_mark(at)?;
                    self.stack.push(Value::Tuple(items));
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    let mut items = Vec::with_capacity(n);
                    for _ in 0..n {
                        items.push(self.pop(at)?);
                    }
                    items.reverse();
                    self.stack.push(Value::Tuple(items));
                }
                b']' => self.stack.push(Value::List(Vec::new())),
                b'a' => {
                    let v = self.pop(at)?;
                    match self.top(at)? {
                        Value::List(items) => items.push(v),
                        _ => return Err(self.malformed(at, "APPEND to a non-list")),
                    }
                }
                b'e' => {
                    let vs = self.pop_mark(at)?;
                    match self.top(at)? {
                        Value::List(items) => items.extend(vs),
                        _ => return Err(self.malformed(at, "APPENDS to a non-list")),
                    }
                }
                b'}' => self.stack.push(Value::Dict(Vec::new())),
                b's' => {
                    let v = self.pop(at)?;
                    let k = self.pop(at)?;
                    match self.top(at)? {
                        Value::Dict(items) => items.push((k, v)),
                        _ => return Err(self.malformed(at, "SETITEM on a non-dict")),
                    }
                }
                b'u' => {
                    let vs = self.pop_mark(at)?;
                    if vs.len() % 2 != 0 {
                        return Err(self.malformed(at, "SETITEMS with an odd item count"));
                    }
                    let mut it = vs.into_iter();
                    let mut pairs = Vec::new();
                    while let (Some(k), Some(v)) = (it.next(), it.next()) {
                        pairs.push((k, v));
                    }
                    match self.top(at)? {
                        Value::Dict(items) => items.extend(pairs),
                        _ => return Err(self.malformed(at, "SETITEMS on a non-dict")),
                    }
                }
                b'c' => {
                    let module = self.line()?.to_owned();
                    let name = self.line()?.to_owned();
                    self.stack.push(Value::Global { module, name });
                }
                b'q' => {
                    let k = self.u8()? as u32;
                    self.memo_put(k, at)?;
                }
                b'r' => {
                    let k = self.u32()?;
                    self.memo_put(k, at)?;
                }
                0x94 => {
                    let k = self.memo.len() as u32;
                    self.memo_put(k, at)?;
                }
                b'h' => {
                    let k = self.u8()? as u32;
                    self.memo_get(k, at)?;
                }
                b'j' => {
                    let k = self.u32()?;
                    self.memo_get(k, at)?;
                }
                b'Q' => {
                    let pid = self.pop(at)?;
                    let storage =
                        storage_from_persistent_id(pid).map_err(|m| self.malformed(at, &m))?;
                    self.stack.push(storage);
                }
                b'R' => {
                    let args = self.pop(at)?;
                    let func = self.pop(at)?;
                    let v = reduce(func, args).map_err(|m| self.malformed(at, &m))?;
                    self.stack.push(v);
                }
                0x81 => {
                    // NEWOBJ: cls.__new__(cls, *args), kept opaque.
                    let _args = self.pop(at)?;
                    let cls = self.pop(at)?;
                    let v = match cls {
                        Value::Global { module, name } => Value::Object { module, name },
                        _ => return Err(self.malformed(at, "NEWOBJ on a non-class")),
                    };
                    self.stack.push(v);
                }
                b'b' => {
                    // BUILD: set state; a state dict's `_metadata` is not needed.
                    let _state = self.pop(at)?;
                    self.top(at)?;
                }
                _ => {
                    return Err(TorchPickleError::UnsupportedOpcode {
                        opcode: op,
                        offset: at,
                    })
                }
            }
        }
    }
}

fn long_from_bytes(b: &[u8]) -> Value {
    if b.len() <= 8 {
        let fill = if b.last().is_some_and(|x| x & 0x80 != 0) {
            0xff
        } else {
            0
        };
        let mut buf = [fill; 8];
        buf[..b.len()].copy_from_slice(b);
        Value::Int(i64::from_le_bytes(buf))
    } else {
        Value::BigInt(b.to_vec())
    }
}

fn storage_from_persistent_id(pid: Value) -> Result<Value, String> {
    let Value::Tuple(items) = pid else {
        return Err(format!("persistent id is a {}, not a tuple", pid.kind()));
    };
    match items.as_slice() {
        [Value::Str(tag), Value::Global { name: class, .. }, Value::Str(key), _location, numel, ..]
            if tag == "storage" =>
        {
            let dtype = TorchDtype::from_storage_class(class)
                .ok_or_else(|| format!("unsupported storage type {class}"))?;
            let numel = numel
                .as_usize()
                .ok_or_else(|| format!("storage {key} has a bad element count"))?;
            Ok(Value::Storage {
                key: key.clone(),
                dtype,
                numel,
            })
        }
        _ => Err("persistent id is not a storage record".into()),
    }
}

fn usize_tuple(v: &Value, what: &str) -> Result<Vec<usize>, String> {
    match v {
        Value::Tuple(items) => items
            .iter()
            .map(|x| {
                x.as_usize()
                    .ok_or_else(|| format!("{what} has a non-integer entry"))
            })
            .collect(),
        _ => Err(format!("{what} is not a tuple")),
    }
}

fn reduce(func: Value, args: Value) -> Result<Value, String> {
    let Value::Global { module, name } = func else {
        return Err(format!("REDUCE on a {}", func.kind()));
    };
    match (module.as_str(), name.as_str()) {
        ("collections", "OrderedDict") => Ok(Value::Dict(Vec::new())),
        ("torch._utils", "_rebuild_tensor_v2") | ("torch._utils", "_rebuild_tensor") => {
            let Value::Tuple(a) = args else {
                return Err("tensor rebuild arguments are not a tuple".into());
            };
            let [storage, offset, size, stride, ..] = a.as_slice() else {
                return Err("tensor rebuild has too few arguments".into());
            };
            let Value::Storage { key, dtype, numel } = storage else {
                return Err("tensor rebuild without a storage".into());
            };
            Ok(Value::Tensor(Box::new(TensorRef {
                storage_key: key.clone(),
                dtype: *dtype,
                storage_numel: *numel,
                offset: offset
                    .as_usize()
                    .ok_or("tensor storage offset is not an integer")?,
                shape: usize_tuple(size, "tensor size")?,
                stride: usize_tuple(stride, "tensor stride")?,
            })))
        }
        _ => Ok(Value::Object { module, name }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes a legacy file the way `torch.save` (protocol 2) lays one out, for a
    /// state dict of f32 tensors that each own a storage.
    fn legacy_file(tensors: &[(&str, Vec<usize>, Vec<f32>)]) -> Vec<u8> {
        let mut f = Vec::new();
        // Magic (LONG1, 10 bytes).
        f.extend_from_slice(&[0x80, 2, 0x8a, 10]);
        f.extend_from_slice(&LEGACY_MAGIC.to_le_bytes()[..10]);
        f.push(b'.');
        f.extend_from_slice(&[0x80, 2, b'M']);
        f.extend_from_slice(&1001u16.to_le_bytes());
        f.push(b'.');
        f.extend_from_slice(&[0x80, 2, b'}', b'(']);
        push_str(&mut f, "little_endian");
        f.push(0x88);
        f.extend_from_slice(b"u.");
        // State dict.
        f.extend_from_slice(&[0x80, 2]);
        f.extend_from_slice(b"ccollections\nOrderedDict\nq\x00)R(");
        for (i, (name, shape, _)) in tensors.iter().enumerate() {
            push_str(&mut f, name);
            f.extend_from_slice(b"ctorch._utils\n_rebuild_tensor_v2\n((");
            push_str(&mut f, "storage");
            f.extend_from_slice(b"ctorch\nFloatStorage\n");
            push_str(&mut f, &format!("{}", 1000 + i));
            push_str(&mut f, "cpu");
            let numel: usize = shape.iter().product();
            f.push(b'J');
            f.extend_from_slice(&(numel as u32).to_le_bytes());
            f.extend_from_slice(b"NtQK\x00(");
            for &d in shape {
                f.push(b'K');
                f.push(d as u8);
            }
            f.push(b't');
            let mut stride = vec![1usize; shape.len()];
            for d in (0..shape.len().saturating_sub(1)).rev() {
                stride[d] = stride[d + 1] * shape[d + 1];
            }
            f.push(b'(');
            for s in stride {
                f.push(b'K');
                f.push(s as u8);
            }
            f.extend_from_slice(b"t\x89h\x00)RtR");
        }
        f.extend_from_slice(b"u}b.");
        f.extend_from_slice(&[0x80, 2, b']', b'(']);
        for i in 0..tensors.len() {
            push_str(&mut f, &format!("{}", 1000 + i));
        }
        f.extend_from_slice(b"e.");
        for (_, _, values) in tensors {
            f.extend_from_slice(&(values.len() as i64).to_le_bytes());
            for v in values {
                f.extend_from_slice(&v.to_le_bytes());
            }
        }
        f
    }

    fn push_str(f: &mut Vec<u8>, s: &str) {
        f.push(b'X');
        f.extend_from_slice(&(s.len() as u32).to_le_bytes());
        f.extend_from_slice(s.as_bytes());
    }

    fn sample() -> Vec<u8> {
        legacy_file(&[
            ("a.weight", vec![2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
            ("b", vec![4], vec![-1.5, 0.0, 0.25, 7.0]),
        ])
    }

    #[test]
    fn reads_tensors_in_order_with_values() {
        let t = read_legacy_state_dict(&sample()).unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!(t[0].name, "a.weight");
        assert_eq!(t[0].shape, vec![2, 3]);
        assert_eq!(t[0].to_f32().unwrap(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(t[1].name, "b");
        assert_eq!(t[1].to_f32().unwrap(), vec![-1.5, 0.0, 0.25, 7.0]);
    }

    #[test]
    fn every_truncation_is_an_error_not_a_panic() {
        let f = sample();
        for n in 0..f.len() {
            assert!(
                read_legacy_state_dict(&f[..n]).is_err(),
                "prefix of {n} bytes"
            );
        }
    }

    #[test]
    fn truncated_storage_is_named() {
        let f = sample();
        let err = read_legacy_state_dict(&f[..f.len() - 3]).unwrap_err();
        assert!(matches!(err, TorchPickleError::Truncated(_)), "{err}");
        assert!(err.to_string().contains("storage 1001"), "{err}");
    }

    #[test]
    fn zip_checkpoint_is_not_legacy() {
        let err = read_legacy_state_dict(b"PK\x03\x04rest of a zip").unwrap_err();
        assert!(
            matches!(
                err,
                TorchPickleError::UnsupportedOpcode { .. } | TorchPickleError::NotLegacy(_)
            ),
            "{err}"
        );
    }

    #[test]
    fn strided_view_is_copied_contiguous() {
        // A transposed 2×3 view of a 3×2 storage.
        let mut t = TensorRef {
            storage_key: "s".into(),
            dtype: TorchDtype::F32,
            storage_numel: 6,
            offset: 0,
            shape: vec![2, 3],
            stride: vec![1, 2],
        };
        let bytes: Vec<u8> = [0f32, 1., 2., 3., 4., 5.]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let storages = HashMap::from([("s".to_string(), bytes.as_slice())]);
        let out = t.materialise("x".into(), &storages).unwrap();
        assert_eq!(out.to_f32().unwrap(), vec![0., 2., 4., 1., 3., 5.]);
        t.offset = 1;
        let err = t.materialise("x".into(), &storages).unwrap_err();
        assert!(err.to_string().contains("view reaches element 6"), "{err}");
    }

    #[test]
    fn negative_long_decodes() {
        assert_eq!(long_from_bytes(&[0xff]), Value::Int(-1));
        assert_eq!(long_from_bytes(&[0x00, 0x01]), Value::Int(256));
    }
}
