"""Layer 5, output: atomic files and output directories, CSV/JSON, rerun recordings, HTML reports, video, live view."""
