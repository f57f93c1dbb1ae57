//! The trainers' progress bar on stderr (an `indicatif` bar with the `io` feature, nothing
//! without it): one position per epoch, a message per step.

/// The bar's stand-in without the `io` feature.
#[cfg(not(feature = "io"))]
pub(crate) struct NoBar;

#[cfg(not(feature = "io"))]
impl NoBar {
    pub(crate) fn set_message(&self, _: String) {}
    pub(crate) fn inc(&self, _: u64) {}
    pub(crate) fn finish(&self) {}
    pub(crate) fn println(&self, _: String) {}
}

/// No bar without the `io` feature.
#[cfg(not(feature = "io"))]
pub(crate) fn bar(_show: bool, _epochs: usize, _done: usize) -> Option<NoBar> {
    None
}

/// A bar over `epochs` epochs, `done` already done, drawn on stderr when `show`.
#[cfg(feature = "io")]
pub(crate) fn bar(show: bool, epochs: usize, done: usize) -> Option<indicatif::ProgressBar> {
    show.then(|| {
        let bar = indicatif::ProgressBar::with_draw_target(
            Some(epochs as u64),
            indicatif::ProgressDrawTarget::stderr(),
        );
        if let Ok(style) = indicatif::ProgressStyle::with_template(
            "epoch {pos}/{len} [{elapsed_precise}] {bar:30} {msg}",
        ) {
            bar.set_style(style);
        }
        bar.set_position(done as u64);
        bar
    })
}
