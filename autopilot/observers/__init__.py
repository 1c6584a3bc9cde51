"""Observers (chapter 6): PCH (INS + depth), fused with beacon fixes; pure core."""
