"""Infrastructure every layer uses: input errors, atomic output files, progress lines, the strict TOML
reader and the shipped data files."""
