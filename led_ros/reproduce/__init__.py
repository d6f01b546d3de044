"""``led-ros reproduce``: the paper's whole study as one resumable campaign, with its report."""
