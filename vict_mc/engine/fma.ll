; Fused multiply-add for the Taichi kernels (vict_mc/engine/kernels.py), linked by Taichi's
; bitcode external-function call. Taichi 1.7.4 sets no `contract` flag, so its JIT never fuses
; a * b + c; this helper does, and its `reassoc` flag lets LLVM vectorise reductions built on it.
; Taichi passes local variables by pointer. Build: llvm-as fma.ll -o fma.bc (LLVM <= 15).
; The data layout is x86-64's: Taichi warns when linking modules whose layouts differ.
target datalayout = "e-m:e-p270:32:32-p271:32:32-p272:64:64-i64:64-f80:128-n8:16:32:64-S128"

declare double @llvm.fmuladd.f64(double, double, double)

; *acc = *x * *y + *acc
define void @fma_acc(double* %acc, double* %x, double* %y) alwaysinline {
  %a = load double, double* %acc
  %xv = load double, double* %x
  %yv = load double, double* %y
  %r = call reassoc nsz contract double @llvm.fmuladd.f64(double %xv, double %yv, double %a)
  store double %r, double* %acc
  ret void
}
