//! A log's bytes read in order, from memory or through a buffer from a reader, so that a
//! vehicle log of gigabytes is parsed as it is read and costs only what is kept of it.

/// The bytes a streamed read ([`super::ulog::read_from`], [`super::dataflash::read_from`]) holds of a log at once: 96 KiB, more than a whole message (a ULog's at most
/// 3 + 65,535 bytes, a DataFlash one's 255) and reads large enough that the system calls cost little beside the copy,
/// yet under the size from which allocators map fresh pages for each buffer (glibc's 128 KiB),
/// so that a read of a small log costs no page faults for it.
pub(crate) const BUFFER_BYTES: usize = 96 << 10;

/// Where a log's bytes come from: memory or a reader.
pub(crate) trait Source {
    /// The next `n` bytes (n ≤ [`BUFFER_BYTES`]), or `None` when the log ends before them.
    fn take(&mut self, n: usize) -> std::io::Result<Option<&[u8]>>;
    /// The next `n` bytes without taking them, or `None` when the log ends before them.
    fn peek(&mut self, n: usize) -> std::io::Result<Option<&[u8]>>;
}

pub(crate) struct InMemory<'a> {
    pub(crate) bytes: &'a [u8],
    pub(crate) at: usize,
}

impl Source for InMemory<'_> {
    #[inline]
    fn take(&mut self, n: usize) -> std::io::Result<Option<&[u8]>> {
        let taken = self.bytes.get(self.at..self.at + n);
        if taken.is_some() {
            self.at += n;
        }
        Ok(taken)
    }

    #[inline]
    fn peek(&mut self, n: usize) -> std::io::Result<Option<&[u8]>> {
        Ok(self.bytes.get(self.at..self.at + n))
    }
}

/// A reader's bytes through a buffer: `buffer[start..end]` is read and not yet taken.
pub(crate) struct Buffered<R> {
    source: R,
    buffer: Vec<u8>,
    start: usize,
    end: usize,
    done: bool,
}

impl<R: std::io::Read> Source for Buffered<R> {
    #[inline]
    fn take(&mut self, n: usize) -> std::io::Result<Option<&[u8]>> {
        if !self.holds(n)? {
            return Ok(None);
        }
        self.start += n;
        Ok(Some(&self.buffer[self.start - n..self.start]))
    }

    #[inline]
    fn peek(&mut self, n: usize) -> std::io::Result<Option<&[u8]>> {
        Ok(self.holds(n)?.then(|| &self.buffer[self.start..self.start + n]))
    }
}

impl<R: std::io::Read> Buffered<R> {
    /// `source` read through `buffer` (its length the most held at once).
    pub(crate) fn new(source: R, buffer: Vec<u8>) -> Self {
        Buffered { source, buffer, start: 0, end: 0, done: false }
    }

    /// Whether the buffer holds the next `n` bytes, read from the source first where it does not.
    #[inline]
    fn holds(&mut self, n: usize) -> std::io::Result<bool> {
        if self.end - self.start < n {
            self.fill(n)?;
        }
        Ok(self.end - self.start >= n)
    }

    /// Reads until the buffer holds `n` bytes or the source ends, moving what it holds to its
    /// start when `n` would not fit after it.
    #[cold]
    fn fill(&mut self, n: usize) -> std::io::Result<()> {
        while self.end - self.start < n && !self.done {
            if self.buffer.len() - self.start < n {
                self.buffer.copy_within(self.start..self.end, 0);
                self.end -= self.start;
                self.start = 0;
            }
            match self.source.read(&mut self.buffer[self.end..]) {
                Ok(0) => self.done = true,
                Ok(read) => self.end += read,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }
}
