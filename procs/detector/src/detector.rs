//! The stateful detector: full-frame first detection through the pyramid, then tracking
//! windows, sub-pixel refinement, all in buffers allocated at construction.

use thiserror::Error;

use crate::affinity::{Evaluation, EvaluationError};
use crate::config::{ConfigError, DetectorConfig};
use crate::image::{GreyImage, subsample};
use crate::kernel::Sweep;
use crate::search::{Peak, Searcher, Thresholds, suppress_non_maxima};
use crate::sobel::Region;
use crate::subpixel::Refiner;

/// A circle found in an image, in pixels ((0, 0) at the centre of the top-left pixel, x to
/// the right, y down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    /// x of the centre.
    pub x_px: f64,
    /// y of the centre.
    pub y_px: f64,
    /// Radius.
    pub radius_px: f64,
    /// Affinity A_r of the integer circle (eq. 3), in [0, 1]: the mean squared radial
    /// component of the contrast-normalised gradient on the circle.
    pub score: f32,
    /// RMS distance of the contour points from the circle when centre and radius come from
    /// the sub-pixel fit (IV-D); `None` when they are the integer centre pixel and radius.
    pub fit_residual_px: Option<f64>,
}

/// How a frame was searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchKind {
    /// The whole image, no ball being tracked.
    FullFrame,
    /// Only the tracking window, which held the ball.
    Window,
    /// The tracking window, which had lost the ball, then the whole image.
    WindowThenFullFrame,
}

/// The circles found in one frame, best first, and how they were searched for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection<'a> {
    /// Circles best first; empty when there is no ball.
    pub circles: &'a [Circle],
    /// Which search produced them.
    pub search: SearchKind,
    /// The pixels that search covered: the tracking window clipped to the image, or the
    /// whole image.
    pub region: Region,
}

/// A square search window: the region searched is the square of pixels within `side_px/2`
/// (rounded down) of the centre pixel, so an odd side, clipped to the image; circles must lie
/// inside it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SearchWindow {
    /// x of the window's centre, in pixels.
    pub x_px: f64,
    /// y of the window's centre, in pixels.
    pub y_px: f64,
    /// Side of the window, in pixels.
    pub side_px: usize,
    /// Smallest radius searched, in pixels.
    pub radius_min_px: usize,
    /// Largest radius searched, in pixels.
    pub radius_max_px: usize,
}

/// Why a [`Detector`] cannot be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DetectorCreateError {
    /// The configuration is inconsistent.
    #[error("invalid detector configuration: {0}")]
    Config(#[from] ConfigError),
    /// The configured evaluation path cannot run here.
    #[error(transparent)]
    Evaluation(#[from] EvaluationError),
    /// The largest image has no pixels.
    #[error("largest image size {width}×{height} has no pixels")]
    EmptyMaxSize {
        /// Largest width given.
        width: usize,
        /// Largest height given.
        height: usize,
    },
}

/// Why a frame cannot be searched.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum DetectError {
    /// The image exceeds the size the detector was built for.
    #[error("{width}×{height} image exceeds the detector's maximum of {max_width}×{max_height}")]
    ImageTooLarge {
        /// Width of the image.
        width: usize,
        /// Height of the image.
        height: usize,
        /// Largest width the detector was built for.
        max_width: usize,
        /// Largest height the detector was built for.
        max_height: usize,
    },
    /// The frame is older than the previous one.
    #[error("frame stamp {stamp_nanos} ns precedes the previous frame's {previous_nanos} ns")]
    StampWentBackwards {
        /// Stamp of this frame.
        stamp_nanos: u64,
        /// Stamp of the previous frame.
        previous_nanos: u64,
    },
    /// The window's centre is not finite, its radii are not 1 ≤ min ≤ max ≤ the largest
    /// radius the detector tracks, or its side is zero.
    #[error(
        "search window at ({x_px}, {y_px}) side {side_px} px radii {radius_min_px}..={radius_max_px} px is invalid (radii must be 1..={radius_limit_px})"
    )]
    InvalidWindow {
        /// x of the window's centre.
        x_px: f64,
        /// y of the window's centre.
        y_px: f64,
        /// Side given.
        side_px: usize,
        /// Smallest radius given.
        radius_min_px: usize,
        /// Largest radius given.
        radius_max_px: usize,
        /// Largest radius the detector has kernels for.
        radius_limit_px: usize,
    },
}

/// Full-resolution peaks kept from the confirmation of one coarse candidate.
const CONFIRMED_PER_COARSE: usize = 3;

/// Largest radius, as a multiple of a candidate's, of the ball it may be the lit cap of. A
/// ball lit from above whose lower half is as dark as the floor behind it reads as its cap: a
/// smaller circle through its upper rim and its terminator, centred above the ball's centre,
/// which the verification then rejects. On the simulated camera's frames the ball's own
/// circle still scores over `response_min` and fits its contour within 0.16 px; the caps'
/// radii were 0.6–0.7 of the ball's.
const CAP_GROWTH: f64 = 1.6;

/// Largest difference in centre coordinates and in radius, in pixels, of a grown circle from
/// a rejected candidate that makes it that candidate's twin rather than another circle.
const TWIN_PX: usize = 2;

/// Most rejected candidates, and most unconfirmed coarse candidates, of a full-frame search
/// whose grown circles are searched.
const GROWN_CAPS: usize = 3;

/// Largest RMS distance of a grown circle's contour points from it, in pixels, whatever its
/// response (and at most `weak_max_residual_px`): a second guess must fit more closely. On
/// the simulated camera's ball-free frames a grown circle fitted at 0.29 px.
const GROWN_MAX_RESIDUAL_PX: f64 = 0.2;

/// Least radius a circle keeps on a pyramid level it is searched on, in that level's pixels:
/// smaller circles on a coarser level were found less often (see `pyramid_levels`).
const MIN_COARSE_RADIUS_PX: usize = 8;

/// What a full-frame candidate of low response must add to the sub-pixel verification: below
/// `response_clear`, clutter scores as well as a shaded or noisy ball, and only a contour
/// circular within `max_residual_px` tells the ball.
#[derive(Debug, Clone, Copy)]
struct WeakFit {
    response_clear: f32,
    max_residual_px: f64,
}

/// The ball being followed: its last circle and rates of change, per nanosecond.
#[derive(Debug, Clone, Copy)]
struct Track {
    x_px: f64,
    y_px: f64,
    radius_px: f64,
    /// (ẋ, ẏ, ṙ) in px/ns, from the last two detections; zero after the first.
    rates: (f64, f64, f64),
    stamp_nanos: u64,
}

/// The circle detector of section IV. Owns every buffer it needs, sized at construction for
/// the largest image, and allocates nothing per frame.
pub struct Detector {
    config: DetectorConfig,
    evaluation: Evaluation,
    max_width: usize,
    max_height: usize,
    searcher: Searcher,
    refiner: Refiner,
    small: Vec<u8>,
    coarse: Vec<Peak>,
    /// Coarse candidates of the last full-frame search that no full-resolution peak
    /// confirmed, at full resolution with the largest radius searched for them: they may be
    /// a ball's lit cap all the same.
    unconfirmed: Vec<Peak>,
    confirmed: Vec<Peak>,
    kept: Vec<Peak>,
    circles: Vec<Circle>,
    /// The pixels the last search covered.
    searched: Region,
    track: Option<Track>,
    /// Radius of the ball when the window last lost it: the full-frame searches that follow
    /// cover it too, since a ball lost near the camera is larger than a first detection's.
    lost_radius_px: Option<f64>,
}

impl Detector {
    /// Builds a detector for images up to `max_width`×`max_height` pixels.
    pub fn new(
        config: DetectorConfig,
        max_width: usize,
        max_height: usize,
    ) -> Result<Self, DetectorCreateError> {
        config.validate()?;
        if max_width == 0 || max_height == 0 {
            return Err(DetectorCreateError::EmptyMaxSize {
                width: max_width,
                height: max_height,
            });
        }
        let evaluation = config
            .evaluation
            .unwrap_or_else(Evaluation::fastest_available)
            .checked()?;
        // The first level's subsampled image is the largest.
        let small_len = max_width.div_ceil(2) * max_height.div_ceil(2);
        let levels = config.pyramid_levels.max(1) as usize;
        let confirmed_len =
            (CONFIRMED_PER_COARSE * config.coarse_candidates * levels).max(config.max_candidates);
        Ok(Self {
            evaluation,
            max_width,
            max_height,
            searcher: Searcher::new(max_width, max_height, config.track_radius_max_px),
            refiner: Refiner::new(&config.subpixel, config.camera, config.track_radius_max_px),
            small: vec![
                0;
                if config.pyramid_levels > 0 {
                    small_len
                } else {
                    0
                }
            ],
            coarse: Vec::with_capacity(config.coarse_candidates),
            unconfirmed: Vec::with_capacity(config.coarse_candidates * levels),
            confirmed: Vec::with_capacity(confirmed_len),
            kept: Vec::with_capacity(confirmed_len),
            circles: Vec::with_capacity(config.max_candidates),
            searched: Region {
                x0: 0,
                y0: 0,
                width: 0,
                height: 0,
            },
            track: None,
            lost_radius_px: None,
            config,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// The evaluation path in use.
    pub fn evaluation(&self) -> Evaluation {
        self.evaluation
    }

    /// Switches the evaluation path; all paths give identical results.
    pub fn set_evaluation(&mut self, evaluation: Evaluation) -> Result<(), EvaluationError> {
        self.evaluation = evaluation.checked()?;
        Ok(())
    }

    /// Forgets the tracked ball: the next frame is searched whole.
    pub fn reset_track(&mut self) {
        self.track = None;
        self.lost_radius_px = None;
    }

    /// Searches one frame taken at `stamp_nanos`: within the tracking window when a ball is
    /// tracked, falling back to the whole image when the window loses it, and the whole
    /// image otherwise. The best circle becomes the tracked ball.
    pub fn detect(
        &mut self,
        image: &GreyImage<'_>,
        stamp_nanos: u64,
    ) -> Result<Detection<'_>, DetectError> {
        self.check_size(image)?;
        let mut search = SearchKind::FullFrame;
        if let Some(track) = self.track {
            if stamp_nanos < track.stamp_nanos {
                return Err(DetectError::StampWentBackwards {
                    stamp_nanos,
                    previous_nanos: track.stamp_nanos,
                });
            }
            let window = self.tracking_window(&track, stamp_nanos);
            self.search_window(image, &window, self.config.window_thresholds());
            search = if self.circles.is_empty() {
                self.lost_radius_px =
                    Some(window.radius_min_px.midpoint(window.radius_max_px) as f64);
                SearchKind::WindowThenFullFrame
            } else {
                SearchKind::Window
            };
        }
        if search != SearchKind::Window {
            let ranges = self.full_frame_radii();
            let follows_ball = self.lost_radius_px.is_some();
            self.search_full_frame(image, ranges, follows_ball);
            if !self.circles.is_empty() {
                self.lost_radius_px = None;
            }
        }
        self.track = self.circles.first().map(|best| {
            let rates = match self.track {
                Some(prev) if search == SearchKind::Window && stamp_nanos > prev.stamp_nanos => {
                    let dt = (stamp_nanos - prev.stamp_nanos) as f64;
                    (
                        (best.x_px - prev.x_px) / dt,
                        (best.y_px - prev.y_px) / dt,
                        (best.radius_px - prev.radius_px) / dt,
                    )
                }
                _ => (0.0, 0.0, 0.0),
            };
            Track {
                x_px: best.x_px,
                y_px: best.y_px,
                radius_px: best.radius_px,
                rates,
                stamp_nanos,
            }
        });
        Ok(Detection {
            circles: &self.circles,
            search,
            region: self.searched,
        })
    }

    /// Searches the whole image for radii r⁻..=r⁺ of the configuration, without touching the
    /// tracked ball. Circles best first.
    pub fn detect_full_frame(&mut self, image: &GreyImage<'_>) -> Result<&[Circle], DetectError> {
        self.check_size(image)?;
        let range = (self.config.radius_min_px, self.config.radius_max_px);
        self.search_full_frame(image, [Some(range), None], false);
        Ok(&self.circles)
    }

    /// Searches only `window` of the image, without touching the tracked ball. Circles best
    /// first.
    pub fn detect_in_window(
        &mut self,
        image: &GreyImage<'_>,
        window: &SearchWindow,
    ) -> Result<&[Circle], DetectError> {
        self.check_size(image)?;
        let limit = self.searcher.radius_max();
        if !(window.x_px.is_finite() && window.y_px.is_finite())
            || window.side_px == 0
            || window.radius_min_px == 0
            || window.radius_min_px > window.radius_max_px
            || window.radius_max_px > limit
        {
            return Err(DetectError::InvalidWindow {
                x_px: window.x_px,
                y_px: window.y_px,
                side_px: window.side_px,
                radius_min_px: window.radius_min_px,
                radius_max_px: window.radius_max_px,
                radius_limit_px: limit,
            });
        }
        self.search_window(image, window, self.config.window_thresholds());
        Ok(&self.circles)
    }

    fn check_size(&self, image: &GreyImage<'_>) -> Result<(), DetectError> {
        if image.width() > self.max_width || image.height() > self.max_height {
            return Err(DetectError::ImageTooLarge {
                width: image.width(),
                height: image.height(),
                max_width: self.max_width,
                max_height: self.max_height,
            });
        }
        Ok(())
    }

    /// The window predicted for the frame at `stamp_nanos` (IV-C): the tracked centre and
    /// radius moved on by their rates, a side of `side_per_diameter` diameters (at least
    /// `min_side_px`, and enough for the largest radius to move `min_centre_slack_px`), and
    /// radii within `radius_margin_px` of the prediction.
    fn tracking_window(&self, track: &Track, stamp_nanos: u64) -> SearchWindow {
        let w = &self.config.window;
        let dt = (stamp_nanos - track.stamp_nanos) as f64;
        let (vx, vy, vr) = track.rates;
        let limit = self.searcher.radius_max();
        let radius = (track.radius_px + vr * dt).round().clamp(1.0, limit as f64) as usize;
        let radius_min_px = radius.saturating_sub(w.radius_margin_px).max(1);
        let radius_max_px = radius.saturating_add(w.radius_margin_px).min(limit);
        let side = (w.side_per_diameter * 2.0 * track.radius_px).round() as usize;
        let side_px = side.max(w.min_side_px).max(
            radius_max_px
                .saturating_add(w.min_centre_slack_px)
                .saturating_mul(2)
                .saturating_add(1),
        );
        SearchWindow {
            x_px: track.x_px + vx * dt,
            y_px: track.y_px + vy * dt,
            side_px,
            radius_min_px,
            radius_max_px,
        }
    }

    /// Radii of a full-frame search: r⁻..=r⁺, and a third below and above the radius of a
    /// ball the window has lost. The two ranges stay apart when they do not meet: the radii
    /// between them would cost most of the search and hold neither ball.
    fn full_frame_radii(&self) -> [Option<(usize, usize)>; 2] {
        let (lo, hi) = (self.config.radius_min_px, self.config.radius_max_px);
        let Some(lost) = self.lost_radius_px else {
            return [Some((lo, hi)), None];
        };
        // The pyramid's first level needs 3 px circles.
        let floor = if self.config.pyramid_levels > 0 { 6 } else { 1 };
        let lost_lo = ((lost * 0.67).floor() as usize).max(floor);
        let lost_hi = ((lost * 1.33).ceil() as usize).min(self.searcher.radius_max());
        if lost_lo > hi + 1 || lost_hi + 1 < lo {
            [Some((lo, hi)), Some((lost_lo, lost_hi))]
        } else {
            [Some((lo.min(lost_lo), hi.max(lost_hi))), None]
        }
    }

    /// `follows_ball`: the search is for a ball the window lost (see [`Self::emit`]).
    fn search_full_frame(
        &mut self,
        image: &GreyImage<'_>,
        ranges: [Option<(usize, usize)>; 2],
        follows_ball: bool,
    ) {
        let whole = Region {
            x0: 0,
            y0: 0,
            width: image.width(),
            height: image.height(),
        };
        self.searched = whole;
        self.confirmed.clear();
        self.unconfirmed.clear();
        let levels = self.config.pyramid_levels;
        let c = &self.config;
        let coarse = Thresholds {
            alpha_min: c.alpha_min_coarse,
            response_min: c.response_min_coarse,
        };
        let fine = c.full_resolution_thresholds();
        for (r_lo, r_hi) in ranges.into_iter().flatten() {
            if levels == 0 {
                self.searcher.search(
                    self.evaluation,
                    image,
                    whole,
                    (r_lo, r_hi),
                    Sweep::Every,
                    fine,
                );
                self.keep_distinct_peaks();
                continue;
            }
            // Each band of radii on the coarsest level where its circles keep
            // MIN_COARSE_RADIUS_PX.
            for level in 1..=levels {
                let band_lo = if level == 1 {
                    r_lo
                } else {
                    r_lo.max(MIN_COARSE_RADIUS_PX << level)
                };
                let band_hi = if level == levels {
                    r_hi
                } else {
                    r_hi.min((MIN_COARSE_RADIUS_PX << (level + 1)) - 1)
                };
                if band_lo <= band_hi {
                    self.search_pyramid(image, level, (band_lo, band_hi), (coarse, fine), true);
                }
            }
        }
        self.sort_confirmed();
        self.finish();
        let weak = WeakFit {
            response_clear: self.config.response_clear,
            max_residual_px: self.config.weak_max_residual_px,
        };
        self.emit(image, Some(weak), follows_ball);
        if self.circles.is_empty() {
            let r_hi = ranges.into_iter().flatten().map(|(_, hi)| hi).max();
            self.search_grown_caps(image, r_hi.unwrap_or(0), follows_ball);
        }
    }

    /// When no candidate of a full-frame search verified: the best of them may be the lit
    /// cap of a ball (see [`CAP_GROWTH`]), so the larger circles through each one's rim are
    /// searched at full resolution and verified in turn.
    fn search_grown_caps(&mut self, image: &GreyImage<'_>, r_hi: usize, follows_ball: bool) {
        self.confirmed.clear();
        let fine = self.config.full_resolution_thresholds();
        let nk = self.kept.len().min(GROWN_CAPS);
        let nu = self.unconfirmed.len().min(GROWN_CAPS);
        for k in 0..nk + nu {
            let cap = if k < nk {
                self.kept[k]
            } else {
                self.unconfirmed[k - nk]
            };
            let lo = cap.radius + 1;
            let hi = ((cap.radius as f64 * CAP_GROWTH).ceil() as usize).min(r_hi);
            // Room for radius `hi` with its centre up to `hi − radius` from the cap's.
            let half = (2 * hi).saturating_sub(cap.radius);
            self.confirm(image, (cap.x, cap.y), half, (lo, hi), fine);
        }
        // A twin of a rejected candidate (within TWIN_PX of it in centre and radius) is
        // verified after every other grown circle, so that it suppresses none of them: it
        // is most often refused again, and it outranks the ball it would hide.
        let caps = (&self.kept[..nk], &self.unconfirmed[..nu]);
        let is_twin = |p: &Peak| {
            caps.0.iter().chain(caps.1).any(|q| {
                p.x.abs_diff(q.x) <= TWIN_PX
                    && p.y.abs_diff(q.y) <= TWIN_PX
                    && p.radius.abs_diff(q.radius) <= TWIN_PX
            })
        };
        self.confirmed
            .sort_unstable_by(|a, b| is_twin(a).cmp(&is_twin(b)).then(by_rank(a, b)));
        self.finish();
        let weak = WeakFit {
            response_clear: f32::INFINITY,
            max_residual_px: GROWN_MAX_RESIDUAL_PX.min(self.config.weak_max_residual_px),
        };
        self.emit(image, Some(weak), follows_ball);
    }

    /// IV-C: search every 2^L-th row and column for radii r/2^L, then confirm each coarse
    /// candidate at full resolution within 2^L pixels and radii of its scaled-up circle, into
    /// `confirmed`. With `note_unconfirmed` (a full-frame search, whose image is the whole
    /// frame) the candidates no peak confirmed go to `unconfirmed`.
    fn search_pyramid(
        &mut self,
        image: &GreyImage<'_>,
        level: u32,
        (r_lo, r_hi): (usize, usize),
        (coarse, fine): (Thresholds, Thresholds),
        note_unconfirmed: bool,
    ) {
        let step = 1usize << level;
        let (sw, sh) = subsample(image, step, &mut self.small);
        let small = match GreyImage::new(&self.small[..sw * sh], sw, sh, sw) {
            Ok(small) => small,
            // Only an empty image gives no subsampled image; it holds no circle.
            Err(_) => return,
        };
        let whole = Region {
            x0: 0,
            y0: 0,
            width: sw,
            height: sh,
        };
        let (c_lo, c_hi) = ((r_lo / step).max(1), r_hi.div_ceil(step));
        let c = &self.config;
        self.searcher.search(
            self.evaluation,
            &small,
            whole,
            (c_lo, c_hi),
            Sweep::Sparse,
            coarse,
        );
        // The best local maxima, without suppression: a confirmation searches only ±1 pixel
        // and radius of its coarse circle, so suppressing a neighbour would leave it unsearched,
        // and the neighbour is often the ball's rim beside the stronger pattern of its shading.
        self.coarse.clear();
        let n = self.searcher.peaks.len().min(c.coarse_candidates);
        self.coarse.extend_from_slice(&self.searcher.peaks[..n]);
        for k in 0..self.coarse.len() {
            let p = self.coarse[k];
            let lo = (p.radius * step).saturating_sub(step).max(r_lo);
            let hi = (p.radius * step + step).min(r_hi);
            // Centres within ±step of the scaled-up centre, with room for radius `hi`.
            let before = self.confirmed.len();
            self.confirm(image, (p.x * step, p.y * step), step + hi, (lo, hi), fine);
            if note_unconfirmed
                && self.confirmed.len() == before
                && self.unconfirmed.len() < self.unconfirmed.capacity()
            {
                self.unconfirmed.push(Peak {
                    x: p.x * step,
                    y: p.y * step,
                    radius: hi,
                    ..p
                });
            }
        }
    }

    /// Searches the square of pixels within `half` of `centre` for radii `lo..=hi` at full
    /// resolution, and adds its best peaks to `confirmed`.
    fn confirm(
        &mut self,
        image: &GreyImage<'_>,
        (x, y): (usize, usize),
        half: usize,
        (lo, hi): (usize, usize),
        thresholds: Thresholds,
    ) {
        if lo > hi {
            return;
        }
        let region = clip_square(x as i64, y as i64, half as i64, image);
        self.searcher.search(
            self.evaluation,
            image,
            region,
            (lo, hi),
            Sweep::Every,
            thresholds,
        );
        // Clutter beside the ball can outscore it in the region; the verification of the
        // sub-pixel step later tells them apart.
        let room = self.confirmed.capacity() - self.confirmed.len();
        let n = self
            .searcher
            .peaks
            .len()
            .min(CONFIRMED_PER_COARSE)
            .min(room);
        self.confirmed.extend_from_slice(&self.searcher.peaks[..n]);
    }

    fn search_window(
        &mut self,
        image: &GreyImage<'_>,
        window: &SearchWindow,
        thresholds: Thresholds,
    ) {
        self.confirmed.clear();
        let half = i64::try_from(window.side_px / 2).unwrap_or(i64::MAX);
        // Saturating float-to-int conversion: far-off windows clip to nothing.
        let (cx, cy) = (window.x_px.round() as i64, window.y_px.round() as i64);
        let region = clip_square(cx, cy, half, image);
        self.searched = region;
        let (lo, hi) = (window.radius_min_px, window.radius_max_px);
        // A ball close to the camera fills a large window: searched like the full frame, on
        // the coarsest level that keeps its smallest circle MIN_COARSE_RADIUS_PX, then
        // confirmed.
        let level = (1..=self.config.pyramid_levels)
            .rev()
            .find(|&l| lo >> l >= MIN_COARSE_RADIUS_PX)
            .filter(|_| region.width.min(region.height) > 2 * lo);
        match level {
            Some(level) => {
                let view = image.crop(region);
                self.search_pyramid(&view, level, (lo, hi), (thresholds, thresholds), false);
                for p in &mut self.confirmed {
                    p.x += region.x0;
                    p.y += region.y0;
                }
                self.sort_confirmed();
            }
            None => {
                self.searcher.search(
                    self.evaluation,
                    image,
                    region,
                    (lo, hi),
                    Sweep::Every,
                    thresholds,
                );
                self.keep_distinct_peaks();
            }
        }
        self.finish();
        self.emit(image, None, true);
    }

    /// Confirmations come in coarse order; the full-resolution response decides.
    fn sort_confirmed(&mut self) {
        self.confirmed.sort_unstable_by(by_rank);
    }

    /// The searcher's best peaks that are distinct circles, into `confirmed`: suppressing
    /// neighbours first keeps one ball's many near-duplicate peaks from filling the places
    /// of the other candidates.
    fn keep_distinct_peaks(&mut self) {
        let capacity = self.confirmed.capacity();
        suppress_non_maxima(
            &self.searcher.peaks,
            self.config.nms_radius_factor,
            capacity,
            &mut self.confirmed,
        );
    }

    /// Non-maximum suppression of the confirmed peaks into `kept`, keeping spares for the
    /// candidates the verification may drop.
    fn finish(&mut self) {
        self.kept.clear();
        let spares = self.kept.capacity();
        suppress_non_maxima(
            &self.confirmed,
            self.config.nms_radius_factor,
            spares,
            &mut self.kept,
        );
    }

    /// Turns the kept peaks into circles, refined when configured, until `max_candidates`;
    /// with `weak`, a verified peak whose response is below its `response_clear` must also
    /// fit its contour within its `max_residual_px`. The contour of a ball being followed
    /// (`follows_ball`: in the tracking window, or searched for after the window lost it) may
    /// fit its circle to `max_residual_per_radius` of its radius where that is more than
    /// `max_residual_px`.
    fn emit(&mut self, image: &GreyImage<'_>, weak: Option<WeakFit>, follows_ball: bool) {
        self.circles.clear();
        let subpixel = &self.config.subpixel;
        for p in &self.kept {
            if self.circles.len() >= self.config.max_candidates {
                break;
            }
            let (x, y, r) = (p.x as f64, p.y as f64, p.radius as f64);
            let max_residual_px = if follows_ball {
                subpixel
                    .max_residual_px
                    .max(subpixel.max_residual_per_radius * r)
            } else {
                subpixel.max_residual_px
            };
            let fitted = if subpixel.enabled {
                self.refiner.refine(image, x, y, r, max_residual_px)
            } else {
                None
            };
            let circle = match fitted {
                Some(f)
                    if subpixel.verify
                        && weak.is_some_and(|w| {
                            p.rank < w.response_clear && f.residual_rms_px > w.max_residual_px
                        }) =>
                {
                    continue;
                }
                Some(f) => Circle {
                    x_px: f.circle.x_px,
                    y_px: f.circle.y_px,
                    radius_px: f.circle.radius_px,
                    score: p.score,
                    fit_residual_px: Some(f.residual_rms_px),
                },
                None if subpixel.enabled && subpixel.verify => continue,
                None => Circle {
                    x_px: x,
                    y_px: y,
                    radius_px: r,
                    score: p.score,
                    fit_residual_px: None,
                },
            };
            self.circles.push(circle);
        }
    }
}

/// Best response first; ties by position, so that the order does not depend on the sort.
fn by_rank(a: &Peak, b: &Peak) -> std::cmp::Ordering {
    b.rank
        .total_cmp(&a.rank)
        .then(a.y.cmp(&b.y))
        .then(a.x.cmp(&b.x))
}

/// The square of pixels within `half` of `(x, y)`, clipped to the image (empty when they
/// do not meet).
fn clip_square(x: i64, y: i64, half: i64, image: &GreyImage<'_>) -> Region {
    let clip = |lo: i64, hi: i64, len: usize| {
        let lo = lo.clamp(0, len as i64) as usize;
        let hi = hi.clamp(0, len as i64) as usize;
        (lo, hi.saturating_sub(lo))
    };
    let (x0, width) = clip(
        x.saturating_sub(half),
        x.saturating_add(half).saturating_add(1),
        image.width(),
    );
    let (y0, height) = clip(
        y.saturating_sub(half),
        y.saturating_add(half).saturating_add(1),
        image.height(),
    );
    Region {
        x0,
        y0,
        width,
        height,
    }
}
