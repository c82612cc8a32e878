! A vortex ring's self-induced velocity from Fortran (iso_c_binding): FMM against the direct sum.
! Build: gfortran -O2 -I<dir of vortex_fmm.mod> vortex_fmm.f90 ring.f90 -L target/release -lvortex_fmm_c
program ring
    use, intrinsic :: iso_c_binding
    use vortex_fmm
    implicit none
    integer(c_size_t), parameter :: n = 20000
    real(c_double), parameter :: pi = acos(-1.0d0)
    real(c_double), allocatable, target :: x(:, :), alpha(:, :), u(:, :), u_direct(:, :), g(:, :, :)
    real(c_double) :: sigma, phi, ds, err
    type(vfmm_options) :: options
    type(vfmm_stats) :: stats
    type(c_ptr) :: fmm
    integer(c_size_t) :: p

    allocate(x(3, n), alpha(3, n), u(3, n), u_direct(3, n), g(3, 3, n))
    ds = 2 * pi / n
    sigma = 4 * ds
    do p = 1, n
        phi = 2 * pi * (p - 0.5d0) / n
        x(:, p) = [cos(phi), sin(phi), 0.0d0]
        alpha(:, p) = [-sin(phi) * ds, cos(phi) * ds, 0.0d0]
    end do
    options = vfmm_default_options()
    options%order = 14
    options%theta = 0.4d0
    call ok(vfmm_create(VFMM_KERNEL_GAUSSIAN, sigma, options, fmm))
    call ok(vfmm_evaluate(fmm, n, c_loc(x), c_loc(alpha), c_null_ptr, c_null_ptr, n, c_null_ptr, c_null_ptr, &
        c_loc(u), c_loc(g)))
    call ok(vfmm_last_stats(fmm, stats))
    call ok(vfmm_direct(VFMM_KERNEL_GAUSSIAN, sigma, 0, n, c_loc(x), c_loc(alpha), c_null_ptr, c_null_ptr, n, &
        c_null_ptr, c_null_ptr, c_loc(u_direct), c_null_ptr))
    err = sqrt(sum((u - u_direct)**2) / sum(u_direct**2))
    print '(a, i0, a, f7.3, a, es9.2)', 'Fortran: n = ', n, ', FMM p = 14 theta = 0.4: ', stats%t_total_s, &
        ' s, relative L2 error vs direct ', err
    ! g(j, i, p) = du_i/dx_j at particle p; the ring's self-strain du_x/dx + du_y/dy + du_z/dz = 0.
    print '(a, f9.5, a, es9.2)', 'Fortran: mean axial velocity ', sum(u(3, :)) / n, ', max |div u| ', &
        maxval(abs(g(1, 1, :) + g(2, 2, :) + g(3, 3, :)))
    call vfmm_free(fmm)
    if (err > 1d-6) stop 1

contains

    subroutine ok(status)
        integer(c_int32_t), intent(in) :: status
        if (status /= VFMM_OK) then
            print *, 'vortex-fmm error ', status, ': ', vfmm_last_error()
            stop 2
        end if
    end subroutine
end program ring
