"""What every layer uses: safe file I/O and small text helpers."""
