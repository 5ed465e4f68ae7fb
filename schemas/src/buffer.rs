use std::fmt;
use std::sync::Arc;

/// Where the bytes of a message live: heap memory in-process, a shared-memory sample across
/// processes. The bytes must be 8-byte aligned and must not change while the storage lives.
pub trait Storage: Send + Sync + 'static {
    fn bytes(&self) -> &[u8];
}

/// A message: an immutable, reference-counted, 8-byte-aligned buffer. Cloning it clones a
/// pointer, never the payload; this is what edges carry.
#[derive(Clone)]
pub struct MessageBuf {
    storage: Arc<dyn Storage>,
}

impl MessageBuf {
    pub fn from_storage(storage: Arc<dyn Storage>) -> MessageBuf {
        debug_assert_eq!(storage.bytes().as_ptr() as usize % 8, 0, "storage must be 8-aligned");
        MessageBuf { storage }
    }

    /// Copies `bytes` into a fresh aligned buffer (for tests and for reading files; operators
    /// build messages in place with [`crate::MessageLayout`] instead).
    pub fn copy_from_slice(bytes: &[u8]) -> MessageBuf {
        let mut heap = HeapStorage::zeroed(bytes.len());
        heap.bytes_mut().copy_from_slice(bytes);
        MessageBuf::from_storage(Arc::new(heap))
    }

    pub fn bytes(&self) -> &[u8] {
        self.storage.bytes()
    }

    pub fn len(&self) -> usize {
        self.bytes().len()
    }

    pub fn is_empty(&self) -> bool {
        self.bytes().is_empty()
    }

    /// Address of the first byte; two messages with the same address share one buffer.
    pub fn as_ptr(&self) -> *const u8 {
        self.bytes().as_ptr()
    }

    /// Parses the envelope (checked) without looking at the type-specific part.
    pub fn raw(&self) -> Result<crate::RawMessage<'_>, crate::WireError> {
        crate::RawMessage::parse(self.bytes())
    }
}

impl fmt::Debug for MessageBuf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.raw() {
            Ok(raw) => write!(f, "MessageBuf({}, {} B)", raw.kind_name(), self.len()),
            Err(_) => write!(f, "MessageBuf(malformed, {} B)", self.len()),
        }
    }
}

/// A writable, zeroed, 8-aligned heap buffer that becomes a [`MessageBuf`] without a copy: the
/// memory a producer builds a message in when no other memory (a shared-memory sample) is lent
/// for it.
pub struct HeapBuffer {
    storage: HeapStorage,
}

impl HeapBuffer {
    pub fn zeroed(len: usize) -> HeapBuffer {
        HeapBuffer { storage: HeapStorage::zeroed(len) }
    }

    pub fn bytes(&self) -> &[u8] {
        self.storage.bytes()
    }

    pub fn bytes_mut(&mut self) -> &mut [u8] {
        self.storage.bytes_mut()
    }

    pub fn len(&self) -> usize {
        self.storage.len
    }

    pub fn is_empty(&self) -> bool {
        self.storage.len == 0
    }

    /// Seals the buffer as an immutable message (the same memory, no copy).
    pub fn into_message(self) -> MessageBuf {
        MessageBuf::from_storage(Arc::new(self.storage))
    }
}

/// Heap storage backed by `u64` words, so that the byte view is 8-aligned.
pub(crate) struct HeapStorage {
    words: Box<[u64]>,
    len: usize,
}

impl HeapStorage {
    pub(crate) fn zeroed(len: usize) -> HeapStorage {
        HeapStorage { words: vec![0u64; len.div_ceil(8)].into_boxed_slice(), len }
    }

    pub(crate) fn bytes_mut(&mut self) -> &mut [u8] {
        &mut bytemuck::cast_slice_mut(&mut self.words[..])[..self.len]
    }
}

impl Storage for HeapStorage {
    fn bytes(&self) -> &[u8] {
        &bytemuck::cast_slice(&self.words[..])[..self.len]
    }
}
