//! Memory for one outgoing message, asked for before the message is built: the output
//! allocation hook of [`crate::Outputs::loan`].
//!
//! Why: a message that leaves the process (a 6 MB camera frame to another OS process) should be
//! written once, straight into the transport's memory (a loaned shared-memory sample), not built
//! on the heap and copied. The operator cannot know where its output goes, so it asks the engine
//! for the memory of the message first, builds into it (`Image::build_in`,
//! `RgbdFrame::build_in`), and sends the buffer back with [`crate::Outputs::send_loan`]. Where
//! the engine has nothing better, the memory is a plain heap buffer that becomes the message
//! without a copy, so using the hook never costs more than building on the heap.

use std::any::Any;

use cellflow_schemas::{HeapBuffer, MessageBuf};

/// Memory an engine lends for one outgoing message (a shared-memory sample of a transport).
/// Dropping it unsent gives it back to its owner.
pub trait LentMemory: Send + 'static {
    /// The lent bytes: 8-aligned, exactly the requested length.
    fn bytes(&self) -> &[u8];
    fn bytes_mut(&mut self) -> &mut [u8];
    /// For the engine that lent it, to recognise its own memory when the buffer comes back.
    fn as_any(&self) -> &dyn Any;
    fn into_any(self: Box<Self>) -> Box<dyn Any + Send>;
}

/// Where the bytes of an [`OutputBuffer`] live.
pub enum OutputMemory {
    /// Process memory; it becomes a [`MessageBuf`] without a copy.
    Heap(HeapBuffer),
    /// Memory lent by the engine's transport.
    Lent(Box<dyn LentMemory>),
}

/// A writable, 8-aligned buffer of a fixed length for one outgoing message, from
/// [`crate::Outputs::loan`]. Its initial contents are unspecified (zeroes on the heap, an earlier
/// message's bytes in a reused shared-memory sample): build the whole message into it, as the
/// schema builders' `build_in` do.
pub struct OutputBuffer {
    memory: OutputMemory,
}

impl OutputBuffer {
    /// A zeroed heap buffer of `len` bytes (what [`crate::Emitter::loan`] gives by default).
    pub fn heap(len: usize) -> OutputBuffer {
        OutputBuffer { memory: OutputMemory::Heap(HeapBuffer::zeroed(len)) }
    }

    /// Memory lent by an engine's transport.
    pub fn lent(memory: Box<dyn LentMemory>) -> OutputBuffer {
        OutputBuffer { memory: OutputMemory::Lent(memory) }
    }

    pub fn bytes(&self) -> &[u8] {
        match &self.memory {
            OutputMemory::Heap(heap) => heap.bytes(),
            OutputMemory::Lent(lent) => lent.bytes(),
        }
    }

    pub fn bytes_mut(&mut self) -> &mut [u8] {
        match &mut self.memory {
            OutputMemory::Heap(heap) => heap.bytes_mut(),
            OutputMemory::Lent(lent) => lent.bytes_mut(),
        }
    }

    pub fn len(&self) -> usize {
        self.bytes().len()
    }

    pub fn is_empty(&self) -> bool {
        self.bytes().is_empty()
    }

    /// True when the memory is the engine's (a shared-memory sample), not the heap.
    pub fn is_lent(&self) -> bool {
        matches!(self.memory, OutputMemory::Lent(_))
    }

    /// For emitters: the memory itself.
    pub fn into_memory(self) -> OutputMemory {
        self.memory
    }

    /// For emitters that can only send a [`MessageBuf`]: a heap buffer becomes the message
    /// without a copy; lent memory is copied into a fresh heap message (and given back).
    pub fn into_message(self) -> MessageBuf {
        match self.memory {
            OutputMemory::Heap(heap) => heap.into_message(),
            OutputMemory::Lent(lent) => MessageBuf::copy_from_slice(lent.bytes()),
        }
    }
}

impl std::fmt::Debug for OutputBuffer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let place = if self.is_lent() { "lent" } else { "heap" };
        write!(f, "OutputBuffer({place}, {} B)", self.len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Words(Vec<u64>);

    impl LentMemory for Words {
        fn bytes(&self) -> &[u8] {
            bytemuck::cast_slice(&self.0)
        }
        fn bytes_mut(&mut self) -> &mut [u8] {
            bytemuck::cast_slice_mut(&mut self.0)
        }
        fn as_any(&self) -> &dyn Any {
            self
        }
        fn into_any(self: Box<Self>) -> Box<dyn Any + Send> {
            self
        }
    }

    #[test]
    fn a_heap_buffer_becomes_its_message_without_a_copy() {
        let mut buffer = OutputBuffer::heap(24);
        assert!(!buffer.is_lent());
        assert!(buffer.bytes().iter().all(|&b| b == 0));
        buffer.bytes_mut()[3] = 7;
        let at = buffer.bytes().as_ptr();
        assert_eq!(at as usize % 8, 0);
        let message = buffer.into_message();
        assert_eq!(message.as_ptr(), at, "the same memory");
        assert_eq!(message.bytes()[3], 7);
    }

    #[test]
    fn lent_memory_is_written_in_place_and_copied_only_when_sealed_as_a_heap_message() {
        let mut buffer = OutputBuffer::lent(Box::new(Words(vec![0; 2])));
        assert!(buffer.is_lent());
        buffer.bytes_mut().copy_from_slice(&[1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16]);
        let at = buffer.bytes().as_ptr();
        let message = buffer.into_message();
        assert_ne!(message.as_ptr(), at);
        assert_eq!(message.bytes()[15], 16);
        let OutputMemory::Lent(lent) = OutputBuffer::lent(Box::new(Words(vec![5]))).into_memory() else {
            panic!("lent memory stays lent");
        };
        assert_eq!(lent.as_any().downcast_ref::<Words>().map(|w| w.0[0]), Some(5));
    }
}
