"""Reports: the paper's Tables I-IV from the metrics files (tables), figures (figures), published numbers
(paper_results)."""
