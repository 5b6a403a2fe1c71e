//! Runtime dispatch of the image operations' row loops to an AVX2 build of the same code.
//!
//! The loops are plain Rust over whole rows, which LLVM vectorises; the crate is built for
//! baseline x86-64 (SSE2: four f32 or two f64 lanes), so each hot loop is also compiled
//! inside a function with AVX2 enabled (eight f32 or four f64 lanes) and called there when
//! the processor has it. Both builds are the same IEEE operations in the same order per
//! sample (Rust never fuses a multiply and an add), so they give the same bits; the
//! callers' tests compare the two.

/// Whether the AVX2 builds may run on this processor.
pub(super) fn avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// `fn name / baseline(args) { body }` declares `baseline`, the body as written (inlined
/// into its callers, so built for their target), and `name`, which runs the body built
/// for AVX2 where [`avx2`] allows and `baseline` elsewhere.
macro_rules! dispatch {
    ($(#[$m:meta])* $vis:vis fn $name:ident / $base:ident $(<$($g:ident: $b:path),*>)? ($($a:ident: $t:ty),*) $body:block) => {
        $(#[$m])*
        #[inline(always)]
        $vis fn $base $(<$($g: $b),*>)? ($($a: $t),*) $body

        $(#[$m])*
        #[inline]
        $vis fn $name $(<$($g: $b),*>)? ($($a: $t),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                unsafe fn wide $(<$($g: $b),*>)? ($($a: $t),*) {
                    $base($($a),*)
                }
                if $crate::imageops::simd::avx2() {
                    // SAFETY: AVX2 was detected on this processor.
                    return unsafe { wide($($a),*) };
                }
            }
            $base($($a),*)
        }
    };
}
pub(super) use dispatch;
