//! `mavid bench ... --results FILE`: the results page is written by the benchmarks. Each
//! benchmark owns one block of the page, between `<!-- results:NAME -->` and
//! `<!-- /results:NAME -->`; a run replaces its block with what it printed, the command line
//! and the UTC date, and leaves the rest of the page as it was.

use std::path::Path;

/// Replace (or append) block `name` of the page at `path` with `printed`.
pub fn write_block(path: &Path, name: &str, printed: &str) -> anyhow::Result<()> {
    let page = match std::fs::read_to_string(path) {
        Ok(p) => p,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => "# Measured results\n".into(),
        Err(e) => return Err(e.into()),
    };
    let command: Vec<String> = std::iter::once("mavid".to_string())
        .chain(std::env::args().skip(1))
        .collect();
    let body = block_body(&command.join(" "), printed);
    std::fs::write(path, replace_block(&page, name, &body))?;
    Ok(())
}

/// The block's text: how it was measured, then the output as printed.
fn block_body(command: &str, printed: &str) -> String {
    let fence = if printed.trim_start().starts_with('{') {
        "json"
    } else {
        "text"
    };
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!(
        "Measured by `{command}` at {} ({cores} cores):\n\n```{fence}\n{}\n```\n",
        mavid::report::utc_timestamp_now(),
        printed.trim_end()
    )
}

/// `page` with the block `name` holding `body`; a page without that block gets it appended.
fn replace_block(page: &str, name: &str, body: &str) -> String {
    let open = format!("<!-- results:{name} -->");
    let close = format!("<!-- /results:{name} -->");
    match (page.find(&open), page.find(&close)) {
        (Some(a), Some(b)) if a < b => format!("{}{open}\n{body}{}", &page[..a], &page[b..]),
        _ => format!(
            "{}\n\n## `mavid {}`\n\n{open}\n{body}{close}\n",
            page.trim_end(),
            name.replace('-', " ")
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::replace_block;

    #[test]
    fn a_block_is_replaced_and_the_rest_of_the_page_kept() {
        let page =
            "# R\nintro\n<!-- results:bench-sim -->\nold\n<!-- /results:bench-sim -->\nafter\n";
        let new = replace_block(page, "bench-sim", "new\n");
        assert_eq!(
            new,
            "# R\nintro\n<!-- results:bench-sim -->\nnew\n<!-- /results:bench-sim -->\nafter\n"
        );
        let appended = replace_block(page, "bench-read", "r\n");
        assert!(appended.starts_with(page.trim_end()));
        assert!(
            appended.ends_with("<!-- results:bench-read -->\nr\n<!-- /results:bench-read -->\n")
        );
    }
}
