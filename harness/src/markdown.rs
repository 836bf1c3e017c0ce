//! Markdown tables, written one row at a time: every table the harness prints or writes
//! into `results/` goes through [`Table`], so they all share one layout.

/// How a column is aligned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Align {
    /// Left (`---`): names.
    Left,
    /// Right (`---:`): numbers.
    Right,
}

/// A Markdown table: a header row, an alignment row, then `| cell | cell |` rows.
#[derive(Debug, Clone)]
pub struct Table {
    text: String,
}

impl Table {
    /// A table with these column headers, each aligned as given.
    pub fn new<S: AsRef<str>>(header: &[S], align: &[Align]) -> Self {
        let mut t = Table {
            text: String::new(),
        };
        t.row(header);
        t.text.push('|');
        for a in align {
            t.text.push_str(match a {
                Align::Left => "---|",
                Align::Right => "---:|",
            });
        }
        t.text.push('\n');
        t
    }

    /// A table whose first column is left-aligned and the others right-aligned.
    pub fn labelled<S: AsRef<str>>(header: &[S]) -> Self {
        let align: Vec<Align> = (0..header.len())
            .map(|i| if i == 0 { Align::Left } else { Align::Right })
            .collect();
        Self::new(header, &align)
    }

    /// Appends a row.
    pub fn row<S: AsRef<str>>(&mut self, cells: &[S]) -> &mut Self {
        self.text.push('|');
        for c in cells {
            self.text.push(' ');
            self.text.push_str(c.as_ref());
            self.text.push_str(" |");
        }
        self.text.push('\n');
        self
    }

    /// The table's text, each row ending in a newline.
    pub fn finish(self) -> String {
        self.text
    }
}

impl std::fmt::Display for Table {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.text)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_have_a_header_an_alignment_row_and_rows() {
        let mut t = Table::labelled(&["Model", "SR"]);
        t.row(&["gt", "44.6"]).row(&["blank", ""]);
        assert_eq!(
            t.finish(),
            "| Model | SR |\n|---|---:|\n| gt | 44.6 |\n| blank |  |\n"
        );
        let t = Table::new(&["a", "b"], &[Align::Right, Align::Left]);
        assert_eq!(t.to_string(), "| a | b |\n|---:|---|\n");
    }
}
