//! Drawing the monitor with ratatui: one table row per message, signals wrapped to the
//! width of the last column between fields (`name=value`, never inside one; a field wider
//! than the column is cut with `…`), a status line at the bottom. The same drawing goes to the
//! terminal, to ratatui's `TestBackend` in tests, and to plain text ([`snapshot_text`]) when
//! there is no terminal.
//!
//! ```text
//! Message        ID     Rate/s  Age s  E2E         Cycle  Signals
//! TLDV_Velocity  0x300  100     0.000  ok          0      Velocity_CRC=133 … Vx=12.34 m/s Vy=0.00 m/s! …
//! ```

use super::{MessageRow, MonitorState};
use crate::bus::Timestamp;
use ratatui::backend::TestBackend;
use ratatui::buffer::Buffer;
use ratatui::layout::{Constraint, Flex, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::text::{Line, Span};
use ratatui::widgets::{Cell, Paragraph, Row, Table};
use ratatui::{Frame, Terminal};

/// Widths of the fixed columns (message, ID, rate, age, E2E, cycle).
const FIXED: [u16; 6] = [18, 10, 7, 8, 22, 6];

/// Columns between the table's columns.
const COLUMN_SPACING: u16 = 1;

/// The table's column widths: the fixed columns, then the signals (at least 20 when the
/// screen has room).
fn column_constraints() -> Vec<Constraint> {
    let mut widths: Vec<Constraint> = FIXED.iter().map(|&w| Constraint::Length(w)).collect();
    widths.push(Constraint::Min(20));
    widths
}

fn age_text(row: &MessageRow, now: Timestamp) -> String {
    let us = |t: Timestamp| i128::from(t.secs) * 1_000_000 + i128::from(t.micros);
    let age = (us(now) - us(row.last)).max(0) as f64 / 1e6;
    format!("{age:.3}")
}

fn e2e_text(row: &MessageRow) -> (String, Style) {
    match row.e2e {
        None => ("-".into(), Style::default()),
        Some(v) => {
            let bad = row.crc_errors + row.counter_jumps > 0;
            let text = if bad {
                format!("{v} crc{} cnt{}", row.crc_errors, row.counter_jumps)
            } else {
                v.to_string()
            };
            let color = if v == "ok" && !bad {
                Color::Green
            } else {
                Color::Red
            };
            (text, Style::default().fg(color))
        }
    }
}

/// `text` cut to at most `width` columns, ending in `…` where it was cut.
fn fit(text: String, width: usize) -> String {
    if text.chars().count() <= width {
        return text;
    }
    let mut cut: String = text.chars().take(width.saturating_sub(1)).collect();
    cut.push('…');
    cut
}

/// Signal text wrapped into lines of at most `width` columns, between fields: a field
/// (`name=value`) goes whole onto the next line when it does not fit on this one, and one
/// wider than `width` is cut with `…`.
fn signal_lines(row: &MessageRow, width: usize) -> Vec<Line<'static>> {
    let width = width.max(1);
    let mut lines: Vec<Line<'static>> = Vec::new();
    let mut cur: Vec<Span<'static>> = Vec::new();
    let mut used = 0usize;
    let mut push = |text: String, style: Style, cur: &mut Vec<Span<'static>>, used: &mut usize| {
        let text = fit(text, width);
        let w = text.chars().count();
        if *used > 0 && *used + 1 + w > width {
            lines.push(Line::from(std::mem::take(cur)));
            *used = 0;
        }
        if *used > 0 {
            cur.push(Span::raw(" "));
            *used += 1;
        }
        *used += w;
        cur.push(Span::styled(text, style));
    };
    if row.name == "<unknown>" {
        push(
            format!("data {}", row.data),
            Style::default(),
            &mut cur,
            &mut used,
        );
    }
    for c in &row.signals {
        let (text, style) = if c.invalid {
            (
                format!("{}={}!", c.name, c.text),
                Style::default().fg(Color::Red).add_modifier(Modifier::BOLD),
            )
        } else {
            (format!("{}={}", c.name, c.text), Style::default())
        };
        push(text, style, &mut cur, &mut used);
    }
    if let Some(e) = &row.error {
        push(
            format!("[error: {e}]"),
            Style::default().fg(Color::Red),
            &mut cur,
            &mut used,
        );
    }
    if !cur.is_empty() {
        lines.push(Line::from(cur));
    }
    if lines.is_empty() {
        lines.push(Line::from(""));
    }
    lines
}

/// The status line under the table.
pub(crate) fn status_line(state: &MonitorState, source: &str) -> String {
    let mut s = format!(
        "{source} · {} frames · {} messages",
        state.frames,
        state.rows.len()
    );
    if state.untracked > 0 {
        s.push_str(&format!(
            " · {} frames of further IDs (beyond {} rows) not shown",
            state.untracked,
            super::MAX_ROWS
        ));
    }
    if state.bad_lines > 0 {
        s.push_str(&format!(" · {} bad lines", state.bad_lines));
        if let Some(e) = &state.last_error {
            s.push_str(&format!(" (last: {e})"));
        }
    }
    if state.eof {
        s.push_str(" · end of input");
    }
    s.push_str(" · ! = invalid (validity flag 0 or NA) · q / Ctrl-C quits");
    s
}

/// Rows needed to show everything at `width` columns (header, rows, status).
pub(crate) fn needed_height(state: &MonitorState, width: u16) -> u16 {
    let sig_w = signals_width(width);
    let body: usize = state
        .rows
        .iter()
        .map(|r| signal_lines(r, sig_w).len())
        .sum();
    (body + 3).min(u16::MAX as usize) as u16
}

/// Width of the signals column on a screen `width` columns wide: the table's own layout of
/// [`column_constraints`], so that the lines wrapped to it are the lines the cell shows.
fn signals_width(width: u16) -> usize {
    let columns = Layout::horizontal(column_constraints())
        .flex(Flex::Start)
        .spacing(COLUMN_SPACING)
        .split(Rect::new(0, 0, width, 1));
    usize::from(columns.last().map_or(0, |c| c.width)).max(1)
}

/// Draw the monitor into `area` of `frame`; `now` is the time ages count to.
pub fn render(
    frame: &mut Frame<'_>,
    area: Rect,
    state: &MonitorState,
    now: Timestamp,
    source: &str,
) {
    let [table_area, status_area] =
        Layout::vertical([Constraint::Min(1), Constraint::Length(1)]).areas(area);
    let sig_w = signals_width(area.width);
    let header = Row::new([
        "Message", "ID", "Rate/s", "Age s", "E2E", "Cycle", "Signals",
    ])
    .style(Style::default().add_modifier(Modifier::BOLD | Modifier::UNDERLINED));
    let rows: Vec<Row<'static>> = state
        .rows
        .iter()
        .map(|r| {
            let lines = signal_lines(r, sig_w);
            let h = lines.len() as u16;
            let id = if r.extended {
                format!("{:#010X}", r.id)
            } else {
                format!("{:#05X}", r.id)
            };
            let (e2e, e2e_style) = e2e_text(r);
            let cyc_style = if r.cycle_violations > 0 {
                Style::default().fg(Color::Yellow)
            } else {
                Style::default()
            };
            Row::new(vec![
                Cell::from(r.name.clone()),
                Cell::from(id),
                Cell::from(format!("{:.0}", r.rate(now))),
                Cell::from(age_text(r, now)),
                Cell::from(e2e).style(e2e_style),
                Cell::from(r.cycle_violations.to_string()).style(cyc_style),
                Cell::from(ratatui::text::Text::from(lines)),
            ])
            .height(h)
        })
        .collect();
    let table = Table::new(rows, column_constraints())
        .header(header)
        .flex(Flex::Start)
        .column_spacing(COLUMN_SPACING);
    frame.render_widget(table, table_area);
    frame.render_widget(
        Paragraph::new(status_line(state, source)).style(Style::default().fg(Color::Cyan)),
        status_area,
    );
}

/// The screen as text lines (trailing blanks trimmed).
pub fn buffer_text(buf: &Buffer) -> Vec<String> {
    let area = buf.area;
    (0..area.height)
        .map(|y| {
            let mut s: String = (0..area.width)
                .map(|x| buf[(x, y)].symbol().to_string())
                .collect();
            s.truncate(s.trim_end().len());
            s
        })
        .collect()
}

/// The whole monitor drawn at `width` columns as plain text, for output without a terminal.
pub fn snapshot_text(state: &MonitorState, now: Timestamp, source: &str, width: u16) -> String {
    let height = needed_height(state, width);
    // TestBackend cannot fail (its error type is `Infallible`).
    let Ok(mut term) = Terminal::new(TestBackend::new(width, height));
    let drawn = term.draw(|f| render(f, f.area(), state, now, source));
    if drawn.is_err() {
        return String::new();
    }
    let mut out = buffer_text(term.backend().buffer()).join("\n");
    out.push('\n');
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::candump::parse_line;
    use crate::codec::Database;
    use crate::signals::DEFAULT_DBC;

    /// At every screen width the signal text breaks between fields, never inside one
    /// (`VzAssume` / `d=0` before): each field shows whole on one line, or cut with `…`.
    #[test]
    fn signals_wrap_between_fields_at_every_width() {
        let mut m = MonitorState::new(Database::from_dbc_str(DEFAULT_DBC).unwrap());
        let lines = (0x300..=0x309)
            .map(|id| format!("(1700000000.000000) vcan0 {id:03X}#0000000000000000"));
        for (k, line) in lines.enumerate() {
            m.process(&parse_line(&line, k + 1).unwrap());
        }
        let fields: Vec<String> = m
            .rows
            .iter()
            .flat_map(|r| r.signals.iter())
            .map(|c| format!("{}={}{}", c.name, c.text, if c.invalid { "!" } else { "" }))
            .collect();
        assert!(
            fields.iter().any(|f| f.starts_with("VzAssumed=")),
            "{fields:?}"
        );
        for width in 40..=200u16 {
            let screen = snapshot_text(&m, m.newest, "test", width);
            for f in &fields {
                // Whole, between spaces; or cut with `…` at the end of its line.
                let ok = screen.lines().any(|l| {
                    format!("{l} ").contains(&format!(" {f} "))
                        || (1..f.chars().count()).any(|n| {
                            let cut: String = f.chars().take(n).collect();
                            l.ends_with(&format!(" {cut}…"))
                        })
                });
                assert!(ok, "width {width}: {f:?} broken:\n{screen}");
            }
        }
    }
}
