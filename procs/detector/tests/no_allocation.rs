//! The detector allocates nothing per frame: a counting allocator sees no allocation while
//! frames are searched, whole or windowed.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use common::{Background, Ball, Conditions, render};
use detector::{Detector, GreyImage};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|n| n.set(n.get() + 1));
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn detecting_and_tracking_allocate_nothing() {
    let (w, h) = (200, 150);
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let background = Background::random(&mut rng, w, h);
    let conditions = Conditions {
        noise_sigma: 2.0,
        gain: 1.0,
    };
    let frames: Vec<Vec<u8>> = (0..8)
        .map(|k| {
            let ball = Ball {
                x_px: 50.0 + 4.0 * k as f64,
                y_px: 70.0,
                radius_px: 12.0,
                blur_px: (1.0, 0.0),
                light: (0.2, 0.2, 1.0),
                diffuse: 50.0,
                ambient: 170.0,
            };
            let balls = if k == 5 { vec![] } else { vec![ball] };
            render(&mut rng, w, h, &background, &balls, &conditions)
        })
        .collect();
    let mut sut = Detector::new(common::circles(), w, h).unwrap();
    let before = ALLOCATIONS.with(Cell::get);
    let mut found = 0;
    for (k, pixels) in frames.iter().enumerate() {
        let image = GreyImage::new(pixels, w, h, w).unwrap();
        found += sut
            .detect(&image, k as u64 * 7_000_000)
            .unwrap()
            .circles
            .len();
    }
    let after = ALLOCATIONS.with(Cell::get);
    assert_eq!(after - before, 0);
    // The frames were really searched: 7 balls, full frame, windows, a loss and a recovery.
    assert_eq!(found, 7);
}
