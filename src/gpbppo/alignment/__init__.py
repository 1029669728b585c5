"""Beyond the thesis: infer an expert's preference from demonstrations, align several experts."""
